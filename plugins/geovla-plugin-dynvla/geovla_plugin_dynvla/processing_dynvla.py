"""FAST action tokenizer (Pertsch et al.; DynVLA uses it with scale 10 and 2048 BPE tokens).

Pipeline, as FAST specifies it:

1. poses ``(n, 3)`` -> per-step deltas ``(dx, dy, dheading)`` in the ego frame, heading deltas wrapped
   to ``(-pi, pi]``;
2. quantile normalisation: each dimension mapped so that its 1st and 99th percentile *on the training
   data* become -1 and 1 (``normalization="quantile"``; ``"units"`` divides by fixed ``action_units``
   instead, geovla's former scheme);
3. a type-II orthonormal DCT over the ``n`` steps of each dimension;
4. ``round(coefficient * dct_scale)``, clipped to ``[-max_coefficient, max_coefficient]`` (a safety bound:
   values far outside the training quantiles);
5. the integer matrix flattened low frequency first (frequency-major, dimensions interleaved), trailing
   zeros dropped (the high frequencies a smooth plan lacks), each integer written as one character, and
   optionally (``bpe=True``) byte-pair merges (Hugging Face ``tokenizers``) fitted on the training split.

A token sequence ends in ``<EOA>``; coefficients after it are zero. The base alphabet holds every
quantised value, so any trajectory is encodable and any token sequence covering at most ``3 n``
coefficients decodes to a finite trajectory: constrained decoding relies on that (:meth:`token_lengths`).

Until :meth:`FASTActionTokenizer.fit` sees training data (stage 2 calls the decoder's ``fit_to_targets``),
the statistics and merges come from a seeded synthetic corpus of kinematically plausible trajectories.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.fft import dct, idct
from tokenizers import Tokenizer, models, trainers

from geovla_core import ValidationError

from .configuration_dynvla import DynVLAConfig

_BASE_CODEPOINT = 0x4E00  # printable, no whitespace: one character per quantised value
_MIN_RANGE = 1e-3  # a dimension whose quantiles coincide (e.g. no turning in the data) still normalises


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles to ``(-pi, pi]``."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def pose_deltas(poses: np.ndarray) -> np.ndarray:
    """``(B, n, 3)`` poses -> per-step deltas from the origin, heading deltas wrapped."""
    deltas = np.diff(poses, axis=1, prepend=np.zeros((poses.shape[0], 1, 3)))
    deltas[..., 2] = wrap_angle(deltas[..., 2])
    return deltas


def fit_quantiles(poses: np.ndarray, low: float = 0.01, high: float = 0.99) -> list[list[float]]:
    """Per-dimension ``[q_low, q_high]`` of the deltas of ``(B, n, 3)`` training trajectories."""
    d = pose_deltas(np.asarray(poses, dtype=np.float64)).reshape(-1, 3)
    return [[float(np.quantile(d[:, j], low)), float(np.quantile(d[:, j], high))] for j in range(3)]


class FASTActionTokenizer:
    def __init__(self, config: DynVLAConfig, tokenizer: Tokenizer | None = None,
                 quantiles: list[list[float]] | None = None) -> None:
        self.config = config
        self.n = config.num_poses
        self.clip = config.max_coefficient
        corpus = None
        if quantiles is None:
            quantiles = config.action_quantiles
        if quantiles is None and config.normalization == "quantile":
            corpus = synthetic_trajectories(config)
            quantiles = fit_quantiles(corpus)
        self.quantiles = quantiles
        self._set_scale()
        if tokenizer is None:
            corpus = synthetic_trajectories(config) if corpus is None else corpus
            tokenizer = self._train(corpus)
        self.tokenizer = tokenizer
        self._index()

    @classmethod
    def fit(cls, config: DynVLAConfig, trajectories: np.ndarray) -> FASTActionTokenizer:
        """Quantiles and BPE merges fitted on ``(B, n, 3)`` training trajectories."""
        trajectories = np.asarray(trajectories, dtype=np.float64)
        if trajectories.ndim != 3 or trajectories.shape[1:] != (config.num_poses, 3) or len(trajectories) == 0:
            raise ValidationError(f"FAST tokenizer fit expects trajectories (B, {config.num_poses}, 3), "
                                  f"got {trajectories.shape}")
        quantiles = fit_quantiles(trajectories) if config.normalization == "quantile" else None
        out = cls.__new__(cls)
        out.config, out.n, out.clip, out.quantiles = config, config.num_poses, config.max_coefficient, quantiles
        out._set_scale()
        out.tokenizer = out._train(trajectories)
        out._index()
        return out

    def _set_scale(self) -> None:
        if self.config.normalization == "quantile":
            q = np.asarray(self.quantiles, dtype=np.float64)
            self.center = (q[:, 0] + q[:, 1]) / 2
            self.half_range = np.maximum((q[:, 1] - q[:, 0]) / 2, _MIN_RANGE)
        else:
            self.center = np.zeros(3)
            self.half_range = np.asarray(self.config.action_units, dtype=np.float64)

    def _index(self) -> None:
        vocab = self.tokenizer.get_vocab()
        if len(vocab) > self.config.vocab_size:
            raise ValidationError(f"FAST tokenizer has {len(vocab)} tokens, more than vocab_size {self.config.vocab_size}")
        self._lengths = np.zeros(len(vocab), dtype=np.int64)
        for token, idx in vocab.items():
            self._lengths[idx] = len(token)
        if (self._lengths == 0).any():
            raise ValidationError("FAST tokenizer vocabulary has an empty token")

    # ---------------------------------------------------------------- numeric part
    def normalize(self, deltas: np.ndarray) -> np.ndarray:
        return (deltas - self.center) / self.half_range

    def denormalize(self, values: np.ndarray) -> np.ndarray:
        return values * self.half_range + self.center

    def to_coefficients(self, poses: np.ndarray) -> np.ndarray:
        """``(B, n, 3)`` poses -> ``(B, 3 n)`` quantised, clipped integers in frequency-major order."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (self.n, 3):
            raise ValidationError(f"FAST tokenizer expects trajectories of shape (B, {self.n}, 3), got {poses.shape}")
        if not np.isfinite(poses).all():
            raise ValidationError("FAST tokenizer got a non-finite trajectory")
        coef = dct(self.normalize(pose_deltas(poses)), type=2, norm="ortho", axis=1)
        q = np.clip(np.rint(coef * self.config.dct_scale), -self.clip, self.clip).astype(np.int64)
        return q.reshape(q.shape[0], -1)

    def from_coefficients(self, q: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_coefficients`: ``(B, 3 n)`` integers -> ``(B, n, 3)`` poses."""
        q = np.asarray(q, dtype=np.float64).reshape(-1, self.n, 3)
        deltas = self.denormalize(idct(q / self.config.dct_scale, type=2, norm="ortho", axis=1))
        return np.cumsum(deltas, axis=1)

    # ----------------------------------------------------------------- text part
    def _chars(self, row: np.ndarray) -> str:
        nz = np.flatnonzero(row)
        row = row[: nz[-1] + 1] if len(nz) else row[:0]  # trailing zeros are implied by <EOA>
        return "".join(chr(_BASE_CODEPOINT + int(v) + self.clip) for v in row)

    def symbol_id(self, value: int) -> int:
        """Token id of the single quantised value ``value`` (clipped to the alphabet)."""
        value = max(-self.clip, min(self.clip, int(value)))
        return int(self.tokenizer.token_to_id(chr(_BASE_CODEPOINT + value + self.clip)))

    def alphabet(self) -> list[str]:
        return [chr(_BASE_CODEPOINT + i) for i in range(2 * self.clip + 1)]

    def _train(self, trajectories: np.ndarray) -> Tokenizer:
        alphabet = self.alphabet()
        if not self.config.bpe:  # one token per quantised value
            return Tokenizer(models.BPE(vocab={c: i for i, c in enumerate(alphabet)}, merges=[]))
        tok = Tokenizer(models.BPE())
        trainer = trainers.BpeTrainer(vocab_size=self.config.vocab_size, initial_alphabet=alphabet, special_tokens=[],
                                      show_progress=False, limit_alphabet=len(alphabet))
        tok.train_from_iterator((s for s in (self._chars(r) for r in self.to_coefficients(trajectories)) if s),
                                trainer=trainer)
        missing = [c for c in alphabet if tok.token_to_id(c) is None]
        if missing:
            raise ValidationError(f"BPE vocabulary lacks {len(missing)} base symbols; raise vocab_size")
        return tok

    @property
    def vocab_size(self) -> int:
        return int(self._lengths.shape[0])

    def token_lengths(self) -> np.ndarray:
        """Number of coefficients each token id stands for (``(vocab_size,)``, all >= 1)."""
        return self._lengths.copy()

    def encode(self, poses: np.ndarray) -> list[list[int]]:
        """``(B, n, 3)`` trajectories -> one list of token ids each (``<EOA>`` not included)."""
        strings = [self._chars(r) for r in self.to_coefficients(poses)]
        return [e.ids if s else [] for s, e in zip(strings, self.tokenizer.encode_batch(strings))]

    def decode(self, ids: list[list[int]] | np.ndarray) -> np.ndarray:
        """Token ids (each sequence covering at most ``3 n`` coefficients, the rest zero) -> ``(B, n, 3)`` poses."""
        rows = np.zeros((len(ids), 3 * self.n), dtype=np.int64)
        for i, seq in enumerate(ids):
            text = "".join(self.tokenizer.id_to_token(int(t)) for t in seq)
            if len(text) > 3 * self.n:
                raise ValidationError(f"token sequence {i} covers {len(text)} coefficients, at most {3 * self.n} allowed")
            rows[i, : len(text)] = [ord(c) - _BASE_CODEPOINT - self.clip for c in text]
        return self.from_coefficients(rows)

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        self.tokenizer.save(str(path))

    @classmethod
    def load(cls, path: str | Path, config: DynVLAConfig) -> FASTActionTokenizer:
        return cls(config, Tokenizer.from_file(str(path)))


def cot_sequence(actions, dynamics=None, *, bod: int, eod: int, boa: int):
    """DynVLA's token layout, ``<BOD> d_1 .. d_n <EOD> <BOA> a_1 .. a_L <EOA>`` (``(B, n + 3 + L + 1)``; without
    ``dynamics``: ``<BOA> a_1 .. a_L <EOA>``). ``actions`` ``(B, L + 1)`` are the action ids already ending in
    ``<EOA>`` (then padding), ``dynamics`` ``(B, n)`` the dynamics code ids. Teacher forcing reads
    ``seq[:, :-1]`` and predicts ``seq[:, 1:]``. Torch tensors in, a torch tensor out."""
    import torch

    b = actions.shape[0]

    def col(i: int):
        return torch.full((b, 1), i, dtype=actions.dtype, device=actions.device)

    if dynamics is None:
        return torch.cat([col(boa), actions], 1)
    return torch.cat([col(bod), dynamics.to(actions.device, actions.dtype), col(eod), col(boa), actions], 1)


def synthetic_trajectories(config: DynVLAConfig, count: int | None = None, seed: int | None = None) -> np.ndarray:
    """Seeded unicycle roll-outs ``(count, n, 3)``: speed 0-16 m/s, accel N(0, 1), yaw rate N(0, 0.15) rad/s."""
    rng = np.random.default_rng(config.seed if seed is None else seed)
    count = count or config.tokenizer_corpus_size
    n, dt = config.num_poses, config.interval_s
    speed = rng.uniform(0.0, 16.0, count)
    accel = np.clip(rng.normal(0.0, 1.0, count), -3.0, 2.0)
    yaw_rate = rng.normal(0.0, 0.15, count) * rng.choice([0.2, 1.0, 2.0], count)
    out = np.zeros((count, n, 3))
    x = y = h = np.zeros(count)
    v = speed.copy()
    for k in range(n):
        v = np.maximum(v + accel * dt, 0.0)
        h = h + yaw_rate * dt
        x = x + v * np.cos(h) * dt
        y = y + v * np.sin(h) * dt
        out[:, k] = np.stack([x, y, h], 1)
    return out
