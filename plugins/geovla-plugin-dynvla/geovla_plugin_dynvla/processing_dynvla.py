"""FAST-style action tokenizer: trajectories <-> discrete action tokens.

Pipeline (Pertsch et al., FAST; DynVLA uses it with scale 10 and 2048 BPE tokens):

1. poses ``(n, 3)`` -> per-step deltas ``(dx, dy, dheading)`` in the ego frame, divided by
   ``action_units`` (so one unit is 1 m, 1 m and 0.1 rad by default);
2. a type-II orthonormal DCT over the ``n`` steps of each dimension;
3. ``round(coefficient * dct_scale)``, clipped to ``[-max_coefficient, max_coefficient]``;
4. the integer matrix flattened low frequency first (frequency-major, dimensions interleaved), each
   integer written as one character, and a byte-pair-encoding vocabulary (Hugging Face ``tokenizers``)
   merges frequent runs.

The BPE alphabet holds every quantised value, so any trajectory is encodable and any sequence of
tokens whose characters add up to ``3 n`` decodes to a finite trajectory; that is what constrained
decoding relies on (:meth:`FASTActionTokenizer.token_lengths`).

We train the BPE merges on a seeded synthetic corpus of kinematically plausible trajectories (speed,
acceleration and yaw rate sampled, a unicycle rolled out), so a planner can be built before it sees data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.fft import dct, idct
from tokenizers import Tokenizer, models, trainers

from geovla_core import ValidationError

from .configuration_dynvla import DynVLAConfig

_BASE_CODEPOINT = 0x4E00  # printable, no whitespace: one character per quantised value


class FASTActionTokenizer:
    def __init__(self, config: DynVLAConfig, tokenizer: Tokenizer | None = None) -> None:
        self.config = config
        self.n = config.num_poses
        self.units = np.asarray(config.action_units, dtype=np.float64)
        self.clip = config.max_coefficient
        self.tokenizer = tokenizer if tokenizer is not None else self._train(synthetic_trajectories(config))
        vocab = self.tokenizer.get_vocab()
        self._lengths = np.zeros(len(vocab), dtype=np.int64)
        for token, idx in vocab.items():
            self._lengths[idx] = len(token)
        if (self._lengths == 0).any():
            raise ValidationError("FAST tokenizer vocabulary has an empty token")

    # ---------------------------------------------------------------- numeric part
    def to_coefficients(self, poses: np.ndarray) -> np.ndarray:
        """``(B, n, 3)`` poses -> ``(B, 3 n)`` quantised, clipped integers in frequency-major order."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (self.n, 3):
            raise ValidationError(f"FAST tokenizer expects trajectories of shape (B, {self.n}, 3), got {poses.shape}")
        if not np.isfinite(poses).all():
            raise ValidationError("FAST tokenizer got a non-finite trajectory")
        deltas = np.diff(poses, axis=1, prepend=np.zeros((poses.shape[0], 1, 3))) / self.units
        coef = dct(deltas, type=2, norm="ortho", axis=1)
        q = np.clip(np.rint(coef * self.config.dct_scale), -self.clip, self.clip).astype(np.int64)
        return q.reshape(q.shape[0], -1)

    def from_coefficients(self, q: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_coefficients`: ``(B, 3 n)`` integers -> ``(B, n, 3)`` poses."""
        q = np.asarray(q, dtype=np.float64).reshape(-1, self.n, 3)
        deltas = idct(q / self.config.dct_scale, type=2, norm="ortho", axis=1) * self.units
        return np.cumsum(deltas, axis=1)

    # ----------------------------------------------------------------- text part
    def _chars(self, row: np.ndarray) -> str:
        return "".join(chr(_BASE_CODEPOINT + int(v) + self.clip) for v in row)

    def symbol_id(self, value: int) -> int:
        """Token id of the single quantised value ``value`` (clipped to the alphabet)."""
        value = max(-self.clip, min(self.clip, int(value)))
        return int(self.tokenizer.token_to_id(chr(_BASE_CODEPOINT + value + self.clip)))

    def alphabet(self) -> list[str]:
        return [chr(_BASE_CODEPOINT + i) for i in range(2 * self.clip + 1)]

    def _train(self, trajectories: np.ndarray) -> Tokenizer:
        tok = Tokenizer(models.BPE())
        trainer = trainers.BpeTrainer(
            vocab_size=self.config.vocab_size, initial_alphabet=self.alphabet(), special_tokens=[],
            show_progress=False, limit_alphabet=2 * self.clip + 1,
        )
        tok.train_from_iterator((self._chars(r) for r in self.to_coefficients(trajectories)), trainer=trainer)
        missing = [c for c in self.alphabet() if tok.token_to_id(c) is None]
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
        """``(B, n, 3)`` trajectories -> one list of BPE token ids each."""
        strings = [self._chars(r) for r in self.to_coefficients(poses)]
        return [e.ids for e in self.tokenizer.encode_batch(strings)]

    def decode(self, ids: list[list[int]] | np.ndarray) -> np.ndarray:
        """Token ids (each sequence covering exactly ``3 n`` coefficients) -> ``(B, n, 3)`` poses."""
        rows = []
        for i, seq in enumerate(ids):
            text = "".join(self.tokenizer.id_to_token(int(t)) for t in seq)
            if len(text) != 3 * self.n:
                raise ValidationError(f"token sequence {i} covers {len(text)} coefficients, expected {3 * self.n}")
            rows.append([ord(c) - _BASE_CODEPOINT - self.clip for c in text])
        return self.from_coefficients(np.asarray(rows, dtype=np.int64))

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        self.tokenizer.save(str(path))

    @classmethod
    def load(cls, path: str | Path, config: DynVLAConfig) -> FASTActionTokenizer:
        return cls(config, Tokenizer.from_file(str(path)))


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
