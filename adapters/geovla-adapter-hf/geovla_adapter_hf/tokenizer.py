"""Small tokenizers trained locally with ``tokenizers``, wrapped as ``PreTrainedTokenizerFast`` with a chat template.

Real checkpoints bring their own tokenizer and template; these exist so tiny random backbones can be
built and tested offline. The templates follow each family's conventions for where the image goes.
"""

from __future__ import annotations

from typing import Iterable

from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
from transformers import PreTrainedTokenizerFast

from geovla_core import ValidationError

PAD, IM_START, IM_END = "<pad>", "<|im_start|>", "<|im_end|>"

#: family -> (special tokens it needs, what the chat template writes for one image)
FAMILY_TOKENS: dict[str, tuple[tuple[str, ...], str]] = {
    "llava": (("<image>",), "<image>\n"),
    "qwen2_vl": (("<|vision_start|>", "<|image_pad|>", "<|vision_end|>", "<|video_pad|>"),
                 "<|vision_start|><|image_pad|><|vision_end|>"),
    "internvl": (("<img>", "<IMG_CONTEXT>", "</img>", "<image>"), "<image>\n"),
}

_TEMPLATE = (
    "{% for m in messages %}" + IM_START + "{{ m['role'] }}\n"
    "{% if m['content'] is string %}{{ m['content'] }}{% else %}"
    "{% for c in m['content'] %}{% if c['type'] == 'image' %}IMAGE{% elif c['type'] == 'text' %}{{ c['text'] }}"
    "{% endif %}{% endfor %}{% endif %}" + IM_END + "\n{% endfor %}"
    "{% if add_generation_prompt %}" + IM_START + "assistant\n{% endif %}"
)

#: text every tiny tokenizer sees, so driving prompts and numbers tokenize compactly
BASE_CORPUS: tuple[str, ...] = (
    "As an autonomous driving system, predict the vehicle's trajectory based on:",
    "1. Visual perception from front camera view",
    "2. Historical motion context (last 4 timesteps):",
    "3. Active navigation command: [TURN LEFT] [GO STRAIGHT] [TURN RIGHT] [UNKNOWN]",
    "- t-3: (-4.50, 0.12, 0.01) - t-2: (-3.00, 0.05, 0.00) - t-1: (-1.50, 0.01, 0.00) - t-0: (0.00, 0.00, 0.00)",
    "How many lanes are there? Which lane is the ego vehicle in? What is the road curvature ahead?",
    "The road curves to the left with a radius of about 35 m. The road is straight.",
    "The ego vehicle is about 2.9 m from the left road boundary and about 2.5 m from the right road boundary.",
    "A four-way intersection lies about 42 m ahead. The lane continues straight and merges on the right.",
    "0 1 2 3 4 5 6 7 8 9 . , ; : ? ! ( ) [ ] - m degrees meters left right straight ahead behind lane lanes",
)


def train_tokenizer(corpus: Iterable[str], family: str = "llava", vocab_size: int = 1024) -> PreTrainedTokenizerFast:
    """Train a byte-level BPE tokenizer on ``corpus`` (plus :data:`BASE_CORPUS`) for ``family``.

    Deterministic for a given corpus. Digits are split one per token so numbers in answers have a
    small, shared vocabulary.
    """
    if family not in FAMILY_TOKENS:
        raise ValidationError(f"unknown tokenizer family '{family}'; known: {', '.join(FAMILY_TOKENS)}")
    extra, image_text = FAMILY_TOKENS[family]
    specials = [PAD, IM_START, IM_END, *extra]
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [pre_tokenizers.Digits(individual_digits=True), pre_tokenizers.ByteLevel(add_prefix_space=False)]
    )
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size, special_tokens=specials, show_progress=False,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
    )
    texts = [*BASE_CORPUS, *(t for t in corpus if t)]
    tok.train_from_iterator(texts, trainer)
    wrapped = PreTrainedTokenizerFast(tokenizer_object=tok, pad_token=PAD, eos_token=IM_END,
                                      additional_special_tokens=list(extra))
    wrapped.chat_template = _TEMPLATE.replace("IMAGE", image_text)
    wrapped.padding_side = "right"
    return wrapped
