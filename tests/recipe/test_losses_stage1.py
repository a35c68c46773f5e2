"""Stage-1 objectives against appendix D written out by hand, and the small pieces around them."""

from __future__ import annotations

import math

import pytest
import torch

from geovla_core.errors import ConfigError
from geovla_core.recipe.config import HeadSettings, LossSettings, load_config
from geovla_core.recipe.heads import ContrastiveHeads
from geovla_core.recipe.losses import (info_nce, l2_normalize, pretrain_loss, retrieval_accuracy,
                                       similarity_logits)
from geovla_core.recipe.optim import warmup_cosine


def _appendix_d(z_i, z_t, tau):
    """L_con written exactly as appendix D's sums."""
    b = z_i.shape[0]
    s = [[float(z_i[i] @ z_t[j]) / tau for j in range(b)] for i in range(b)]
    i2t = -sum(s[i][i] - math.log(sum(math.exp(s[i][j]) for j in range(b))) for i in range(b)) / b
    t2i = -sum(s[i][i] - math.log(sum(math.exp(s[j][i]) for j in range(b))) for i in range(b)) / b
    return 0.5 * (i2t + t2i), i2t, t2i


def test_info_nce_matches_appendix_d():
    g = torch.Generator().manual_seed(3)
    z_i, z_t = l2_normalize(torch.randn(5, 7, generator=g)), l2_normalize(torch.randn(5, 7, generator=g))
    con, i2t, t2i = info_nce(similarity_logits(z_i, z_t, 1 / 0.07))
    ref = _appendix_d(z_i.double(), z_t.double(), 0.07)
    assert con.item() == pytest.approx(ref[0], rel=1e-5)
    assert i2t.item() == pytest.approx(ref[1], rel=1e-5)
    assert t2i.item() == pytest.approx(ref[2], rel=1e-5)
    assert i2t.item() != pytest.approx(t2i.item(), rel=1e-3)  # the two directions really differ


def test_info_nce_extremes():
    eye = torch.eye(6)
    assert info_nce(similarity_logits(eye, eye, 100.0))[0].item() < 1e-6
    assert info_nce(torch.zeros(6, 6))[0].item() == pytest.approx(math.log(6))
    with pytest.raises(ValueError):
        info_nce(torch.zeros(3, 4))


def test_l2_normalize_and_pretrain_loss():
    z = l2_normalize(torch.tensor([[3.0, 4.0], [0.0, 2.0]]))
    assert torch.allclose(z.norm(dim=-1), torch.ones(2))
    assert pretrain_loss(torch.tensor(1.5), torch.tensor(2.0), 0.25).item() == pytest.approx(2.0)


def test_retrieval_counts_duplicate_texts_as_correct():
    texts = ["a", "a", "b"]
    logits = torch.tensor([[0.0, 1.0, 0.0],  # image 0 picks text 1: the same text -> correct
                           [0.0, 0.0, 1.0],  # image 1 picks "b" -> wrong
                           [0.0, 0.0, 1.0]])
    m = retrieval_accuracy(logits, texts)
    assert m["i2t_acc"] == pytest.approx(2 / 3)
    assert m["chance"] == pytest.approx((2 / 3 + 2 / 3 + 1 / 3) / 3)
    assert "i2t_group_acc" not in m


def test_recall_at_k_and_its_chance_level():
    texts = ["a", "a", "b", "c"]
    logits = torch.tensor([[0.0, 0.0, 2.0, 1.0],  # top-2 "b", "c": miss at k=2
                           [3.0, 0.0, 2.0, 1.0],  # top-2 "a", "b": hit
                           [0.5, 0.0, -1.0, 1.0],  # top-2 "c", "a" -> miss
                           [0.0, 0.0, 2.0, 1.0]])  # top-2 "b", "c": hit
    m = retrieval_accuracy(logits, texts, ks=(2, 4))
    assert m["i2t_r2"] == pytest.approx(2 / 4)
    assert "i2t_r4" not in m  # k must be smaller than the gallery
    # chance: 1 - C(n-m, 2) / C(n, 2) with n = 4; m = 2 -> 1 - 1/6, m = 1 -> 1 - 3/6
    assert m["chance_r2"] == pytest.approx((2 * (5 / 6) + 2 * (1 / 2)) / 4)
    # the closed form agrees with brute force over random rankings
    from geovla_core.recipe.losses import chance_recall_at_k
    g = torch.Generator().manual_seed(0)
    hits = sum(bool({0, 1} & set(torch.randperm(9, generator=g)[:3].tolist())) for _ in range(4000)) / 4000
    assert chance_recall_at_k(torch.tensor([2]), 9, 3) == pytest.approx(hits, abs=0.03)


def test_retrieval_within_groups_ignores_other_groups_texts():
    texts = ["a", "b", "c", "d"]
    groups = ["lane", "lane", "topology", "topology"]
    logits = torch.tensor([[0.0, 0.5, 9.0, 0.0],  # best overall is "c" (other group); within lane: "b" -> wrong
                           [0.0, 1.0, 9.0, 0.0],  # within lane: "b" -> correct
                           [0.0, 0.0, 1.0, 0.0],  # "c" -> correct
                           [9.0, 0.0, 0.0, 1.0]])  # best overall "a"; within topology: "d" -> correct
    m = retrieval_accuracy(logits, texts, groups)
    assert m["i2t_acc"] == pytest.approx(1 / 4)
    assert m["i2t_group_acc"] == pytest.approx(3 / 4)
    assert m["chance_group"] == pytest.approx(1 / 2) and m["chance"] == pytest.approx(1 / 4)


def test_temperature_fixed_or_learned():
    fixed = ContrastiveHeads(8, 6, HeadSettings(dim=4), LossSettings(tau=0.1))
    assert fixed.logit_scale().item() == pytest.approx(10.0)
    assert "log_logit_scale" not in dict(fixed.named_parameters())
    learned = ContrastiveHeads(8, 6, HeadSettings(dim=4, hidden=5), LossSettings(tau=0.001, learn_tau=True))
    assert "log_logit_scale" in dict(learned.named_parameters())
    assert learned.logit_scale().item() == pytest.approx(100.0)  # clamped at max_logit_scale
    assert learned.g_v(torch.randn(2, 8)).shape == (2, 4) and learned.g_t(torch.randn(2, 6)).shape == (2, 4)


def test_warmup_cosine_schedule():
    f = warmup_cosine(4, 14, min_ratio=0.1)
    assert f(0) == pytest.approx(0.25) and f(3) == pytest.approx(1.0)
    assert f(4) == pytest.approx(1.0)
    assert f(9) == pytest.approx(0.1 + 0.9 * 0.5)
    assert f(14) == pytest.approx(0.1)


def test_config_yaml_dotlist_and_errors(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("optim:\n  lr: 1.0e-3\nlora:\n  rank: 8\n", encoding="utf-8")
    cfg = load_config(path, ["optim.grad_clip=0.5", "loss.qa_weight=0.2"])
    assert (cfg.optim.lr, cfg.optim.grad_clip, cfg.lora.rank, cfg.loss.qa_weight) == (1e-3, 0.5, 8, 0.2)
    assert cfg.lora.alpha == 32.0  # untouched defaults survive
    with pytest.raises(ConfigError, match="lora.rnak|rnak"):
        load_config(path, ["lora.rnak=4"])
    with pytest.raises(ConfigError, match="key=value"):
        load_config(path, ["optim.lr"])
    with pytest.raises(ConfigError, match="batch_size"):
        load_config({"data": {"batch_size": 1}})
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")


def test_shipped_configs_load():
    from importlib.resources import files

    from omegaconf import OmegaConf

    configs = files("geovla_core") / "configs"
    for name, lr in (("pretrain.yaml", 5e-4), ("pretrain_tiny.yaml", 2e-3)):
        cfg = load_config(str(configs / name))
        assert cfg.lora.rank == 16 and cfg.optim.lr == lr
    # the quickstart's stage 1 is the measured pretrain_tiny run (examples/pretrain_tiny.py)
    tiny = load_config(str(configs / "pretrain_tiny.yaml"))
    from geovla_core.quickstart.config import load_quickstart_config

    quick_yaml = load_quickstart_config()  # its schema + the bundled quickstart.yaml
    quick = load_config(OmegaConf.to_container(quick_yaml.pretrain))
    for part in ("lora", "heads", "loss", "optim", "data"):
        assert getattr(quick, part) == getattr(tiny, part), part
    assert quick.epochs == tiny.epochs
    assert dict(quick_yaml.backbone.tiny) == {k: v for k, v in tiny.backbone.config["tiny"].items()
                                              if k not in ("vision", "llm")}
