"""Stage-1 objectives (paper section 3.4, appendix D).

    z = Norm(g(Pool(E(x))))          l2-normalised projections
    s_ij = z_i^I . z_j^T / tau       scaled similarities
    L_con = (L_i2t + L_t2i) / 2      symmetric in-batch InfoNCE
    L_pre = L_con + lambda * L_qa
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F


def l2_normalize(x: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Norm(.): unit l2 norm along the last dimension (computed in float32)."""
    return F.normalize(x.float(), dim=-1, eps=eps)


def similarity_logits(z_image: torch.Tensor, z_text: torch.Tensor, logit_scale: torch.Tensor | float) -> torch.Tensor:
    """``s[i, j] = z_image[i] . z_text[j] / tau`` with ``logit_scale = 1 / tau``: ``(B_image, B_text)``."""
    return logit_scale * (z_image @ z_text.t())


def info_nce(logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(L_con, L_i2t, L_t2i) for a square ``logits`` whose diagonal holds the matched pairs."""
    if logits.ndim != 2 or logits.shape[0] != logits.shape[1]:
        raise ValueError(f"InfoNCE needs square logits (B, B), got {tuple(logits.shape)}")
    target = torch.arange(logits.shape[0], device=logits.device)
    i2t = F.cross_entropy(logits, target)
    t2i = F.cross_entropy(logits.t(), target)
    return 0.5 * (i2t + t2i), i2t, t2i


def pretrain_loss(l_con: torch.Tensor, l_qa: torch.Tensor, qa_weight: float) -> torch.Tensor:
    """L_pre = L_con + lambda * L_qa."""
    return l_con + qa_weight * l_qa


def in_batch_accuracy(logits: torch.Tensor) -> tuple[float, float]:
    """Top-1 image-to-text and text-to-image accuracy of the diagonal pairing."""
    target = torch.arange(logits.shape[0], device=logits.device)
    return (float((logits.argmax(1) == target).float().mean()), float((logits.argmax(0) == target).float().mean()))


def retrieval_accuracy(logits: torch.Tensor, texts: Sequence[str],
                       groups: Sequence[str] | None = None, ks: Sequence[int] = (5, 10)) -> dict[str, float]:
    """Held-out retrieval over a gallery where several images may share one text.

    Image i retrieves correctly when its top text is *equal* to its own text (so duplicates of the
    same answer are not counted as mistakes); chance is the mean fraction of gallery texts equal to
    the query's. Text-to-image is scored the same way by the text of the retrieved image.

    With ``groups`` (e.g. Geo-QA categories) it also reports ``i2t_group_acc`` / ``chance_group``:
    image-to-text retrieval among the gallery texts of the query's own group only. For Geo-QA this
    factors out which *question* an image was asked (the image alone cannot tell whether its answer
    is about lane lines or the next intersection), leaving how well the image matches the answer.

    For each k in ``ks`` (smaller than the gallery) it also reports ``i2t_r{k}``, image-to-text Recall@k
    (an equal text among the image's k best), and ``chance_r{k}``, its exact expectation for a random
    ranking given the duplicates (see :func:`chance_recall_at_k`).
    """
    n = len(texts)
    if logits.shape != (n, n):
        raise ValueError(f"retrieval needs ({n}, {n}) logits, got {tuple(logits.shape)}")
    ids = {t: k for k, t in enumerate(dict.fromkeys(texts))}
    label = torch.tensor([ids[t] for t in texts], device=logits.device)
    same = (label[:, None] == label[None, :]).float()
    i2t = float((label[logits.argmax(1)] == label).float().mean())
    t2i = float((label[logits.argmax(0)] == label).float().mean())
    out = {"i2t_acc": i2t, "t2i_acc": t2i, "chance": float(same.mean(1).mean())}
    for k in ks:
        if k < n:
            out[f"i2t_r{k}"] = recall_at_k(logits, label, k)
            out[f"chance_r{k}"] = chance_recall_at_k(same.sum(1), n, k)
    if groups is not None:
        if len(groups) != n:
            raise ValueError(f"retrieval got {n} texts but {len(groups)} groups")
        gid = {g: k for k, g in enumerate(dict.fromkeys(groups))}
        group = torch.tensor([gid[g] for g in groups], device=logits.device)
        in_group = group[:, None] == group[None, :]
        best = logits.masked_fill(~in_group, float("-inf")).argmax(1)
        out["i2t_group_acc"] = float((label[best] == label).float().mean())
        out["chance_group"] = float(((same * in_group).sum(1) / in_group.sum(1)).mean())
    return out


def recall_at_k(logits: torch.Tensor, label: torch.Tensor, k: int) -> float:
    """Fraction of rows whose ``k`` highest-scoring columns include one with the row's own label."""
    top = logits.topk(k, dim=1).indices
    return float((label[top] == label[:, None]).any(1).float().mean())


def chance_recall_at_k(matches: torch.Tensor, n: int, k: int) -> float:
    """Expected Recall@k of a uniformly random ranking of an ``n``-text gallery in which query i has
    ``matches[i]`` equal texts (itself included): ``1 - C(n - m, k) / C(n, k)``, averaged over queries."""
    m = matches.double()
    # C(n-m, k) / C(n, k) = prod_{j<k} (n - m - j) / (n - j), zero once a factor reaches zero
    j = torch.arange(k, dtype=torch.float64, device=m.device)
    miss = ((n - m[:, None] - j).clamp_min(0) / (n - j)).prod(1)
    return float((1 - miss).mean())
