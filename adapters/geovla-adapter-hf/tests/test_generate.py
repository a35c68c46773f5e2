"""Greedy answers by generation (the appendix-C probe reads them): deterministic, bounded, one per image."""

from __future__ import annotations

import torch

from geovla_adapter_hf.tiny import build_tiny_backbone


def test_generate_answers_is_greedy_and_bounded():
    bb = build_tiny_backbone("llava", corpus=["How many lanes are there?", "There are two lanes."], seed=0,
                             image_size=32, patch_size=8, vision_hidden=32, llm_hidden=32, layers=1, vocab_size=300)
    images = torch.rand(3, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    questions = ["How many lanes are there?", "Which lane?", "Is the road straight or curved ahead?"]
    a = bb.generate_answers(images, questions, max_new_tokens=5)
    b = bb.generate_answers(images, questions, max_new_tokens=5)
    assert a == b and len(a) == 3 and all(isinstance(x, str) for x in a)
    assert bb.generate_answers(images, questions, max_new_tokens=0) == ["", "", ""]
    longer = bb.generate_answers(images, questions, max_new_tokens=9)
    assert all(len(y) >= len(x) for x, y in zip(a, longer))
    # a batch answers each question as it would alone (right padding does not leak across rows)
    assert bb.generate_answers(images[1:2], questions[1:2], max_new_tokens=5) == a[1:2]


def test_generation_never_emits_an_image_token():
    bb = build_tiny_backbone("llava", corpus=["a b c"], seed=1, image_size=32, patch_size=8, vision_hidden=32,
                             llm_hidden=32, layers=1, vocab_size=300)
    with torch.no_grad():  # make the image token the most likely next token everywhere
        bb.model.get_output_embeddings().bias = None
        bb.model.get_output_embeddings().weight[bb.image_token_id] = 100.0
    out = bb.generate_answers(torch.rand(2, 3, 32, 32), ["q one", "q two"], max_new_tokens=4)
    assert len(out) == 2  # before the fix: "Image features and image tokens do not match"
