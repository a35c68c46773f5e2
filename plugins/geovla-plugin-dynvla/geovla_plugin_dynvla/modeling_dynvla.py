"""The DynVLA-style action decoder: FAST action tokens decoded autoregressively from the backbone.

Sequence fed to a causal transformer decoder that cross-attends to the backbone tokens F::

    [history] [ego state] [command] [CV DC_x] [CV DC_y] <BOA> a_1 ... a_L <EOA>

Training is next-token cross-entropy on ``a_1 .. a_L <EOA>`` (the conditioning prefix is never a
target). Inference is greedy decoding constrained so that the tokens always cover exactly ``3 n``
quantised coefficients: a token is allowed only if it fits in what is left, and decoding stops when
nothing is left. Every quantised value is a token of its own, so the constraint can always be met, and
the dequantised, inverse-DCT'd result is finite by construction.

DynVLA also decodes 16 "dynamics tokens" from a VQ tokenizer of future frames before the actions;
our planning samples carry no future frames, so this decoder models the action tokens only.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from geovla_core import BackboneOutput, ValidationError

from .configuration_dynvla import DynVLAConfig
from .processing_dynvla import FASTActionTokenizer

_PREFIX = 5  # history, ego state, command, constant-velocity DC_x and DC_y symbols


def _mlp(d_in: int, d: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d), nn.GELU(), nn.Linear(d, d))


class DynVLADecoder(nn.Module):
    """``ActionDecoder`` over FAST tokens. ``feature_dim`` is the backbone's ``hidden_size`` (d_h)."""

    def __init__(self, config: DynVLAConfig, feature_dim: int, tokenizer: FASTActionTokenizer | None = None):
        super().__init__()
        self.config = config
        self.num_poses, self.interval_s = config.num_poses, config.interval_s
        self.feature_dim = int(feature_dim)
        self.tokenizer = tokenizer or FASTActionTokenizer(config)
        v = self.tokenizer.vocab_size
        self.pad_id, self.boa_id, self.eoa_id = v, v + 1, v + 2
        self.total_vocab = v + 3
        self.max_action_tokens = config.num_coefficients  # worst case: one token per coefficient
        d = config.d_model
        self.feature_proj = nn.Sequential(nn.Linear(self.feature_dim, d), nn.LayerNorm(d))
        self.history_mlp = _mlp(config.history_len * 3, d)
        self.state_mlp = _mlp(4, d)
        self.command_emb = nn.Embedding(4, d)
        self.token_emb = nn.Embedding(self.total_vocab, d)
        self.pos_emb = nn.Embedding(_PREFIX + 1 + self.max_action_tokens + 1, d)
        layer = nn.TransformerDecoderLayer(d, config.num_heads, config.ffn_dim, config.dropout,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.transformer = nn.TransformerDecoder(layer, config.num_layers)
        self.norm = nn.LayerNorm(d)
        # tied input/output embeddings (as in the LMs DynVLA builds on): logits = token_emb(h) + lm_bias. With
        # them, copying a prefix symbol (the constant-velocity DC coefficient below) into the output is one
        # attention hop, not a per-class mapping that ~1k training trajectories cannot teach. (A bias of its
        # own rather than a shared nn.Linear: safetensors refuses tensors shared between two keys.)
        self.lm_bias = nn.Parameter(torch.zeros(self.total_vocab))
        nn.init.normal_(self.token_emb.weight, std=d ** -0.5)  # unit-scale logits at init (N(0, 1) rows give ~sqrt(d))
        lengths = np.concatenate([self.tokenizer.token_lengths(), np.zeros(3, dtype=np.int64)])
        self.register_buffer("token_len", torch.from_numpy(lengths), persistent=False)

    # ------------------------------------------------------------------ pieces
    def _check(self, features: BackboneOutput, history: torch.Tensor) -> None:
        if features.hidden_states.shape[-1] != self.feature_dim:
            raise ValidationError(
                f"dynvla decoder was built for backbone hidden size {self.feature_dim}, "
                f"got hidden states of size {features.hidden_states.shape[-1]}"
            )
        if history.shape[1:] != (self.config.history_len, 3):
            raise ValidationError(f"dynvla decoder expects history (B, {self.config.history_len}, 3), got {tuple(history.shape)}")

    def _prefix(self, history: torch.Tensor, ego_state: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
        c = self.config
        h = self.history_mlp(history.flatten(1).float() / c.history_scale)
        s = self.state_mlp(ego_state.float() / c.state_scale)
        cv = self.token_emb(self.constant_velocity_symbols(ego_state))  # (B, 2, d)
        return torch.cat([torch.stack([h, s, self.command_emb(command.long())], 1), cv], 1)  # (B, 5, d)

    def constant_velocity_symbols(self, ego_state: torch.Tensor) -> torch.Tensor:
        """``(B, 2)`` token ids of the quantised DC coefficients (x, y) of keeping the current velocity.

        A constant-velocity plan has constant per-step deltas, so its FAST code is just these two DC
        symbols (every other coefficient is 0): the current speed, written in the action vocabulary.
        """
        t = self.config.interval_s * np.arange(1, self.num_poses + 1)
        vel = ego_state[:, :2].detach().double().cpu().numpy()
        poses = np.zeros((vel.shape[0], self.num_poses, 3))
        poses[:, :, :2] = vel[:, None, :] * t[None, :, None]
        q = self.tokenizer.to_coefficients(poses)[:, :2]
        ids = [[self.tokenizer.symbol_id(int(v)) for v in row] for row in q]
        return torch.tensor(ids, dtype=torch.long, device=ego_state.device)

    def _memory(self, features: BackboneOutput) -> tuple[torch.Tensor, torch.Tensor]:
        memory = self.feature_proj(features.hidden_states.to(self.token_emb.weight.dtype))
        return memory, ~features.attention_mask.bool()

    def _logits(self, prefix: torch.Tensor, tokens: torch.Tensor, memory: torch.Tensor,
                memory_pad: torch.Tensor) -> torch.Tensor:
        x = torch.cat([prefix, self.token_emb(tokens)], 1)
        x = x + self.pos_emb(torch.arange(x.shape[1], device=x.device))
        causal = nn.Transformer.generate_square_subsequent_mask(x.shape[1], device=x.device, dtype=x.dtype)
        y = self.transformer(x, memory, tgt_mask=causal, tgt_is_causal=True, memory_key_padding_mask=memory_pad)
        return nn.functional.linear(self.norm(y), self.token_emb.weight, self.lm_bias)

    def target_tokens(self, target: torch.Tensor) -> torch.Tensor:
        """Expert trajectories -> ``(B, L + 1)`` token ids ending in ``<EOA>``, padded with ``<PAD>``."""
        ids = self.tokenizer.encode(target.detach().double().cpu().numpy())
        width = max(len(s) for s in ids) + 1
        out = torch.full((len(ids), width), self.pad_id, dtype=torch.long)
        for i, s in enumerate(ids):
            out[i, : len(s)] = torch.tensor(s, dtype=torch.long)
            out[i, len(s)] = self.eoa_id
        return out.to(target.device)

    # --------------------------------------------------------------- the contract
    def loss(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
             command: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Next-token cross-entropy over the action tokens and ``<EOA>`` (mean over real tokens)."""
        self._check(features, history)
        labels = self.target_tokens(target)
        boa = torch.full_like(labels[:, :1], self.boa_id)
        inputs = torch.cat([boa, labels[:, :-1]], 1)  # teacher forcing; inputs under padded labels are ignored
        memory, pad = self._memory(features)
        logits = self._logits(self._prefix(history, ego_state, command), inputs, memory, pad)
        logits = logits[:, _PREFIX:]  # positions <BOA>, a_1, ... predict a_1, ..., <EOA>
        return nn.functional.cross_entropy(logits.transpose(1, 2), labels, ignore_index=self.pad_id)

    @torch.no_grad()
    def generate(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                 command: torch.Tensor) -> list[list[int]]:
        """Constrained greedy decoding: token ids covering exactly ``3 n`` coefficients per sample."""
        self._check(features, history)
        b = history.shape[0]
        memory, pad = self._memory(features)
        prefix = self._prefix(history, ego_state, command)
        remaining = torch.full((b,), self.config.num_coefficients, dtype=torch.long, device=history.device)
        tokens = torch.full((b, 1), self.boa_id, dtype=torch.long, device=history.device)
        chosen: list[torch.Tensor] = []
        is_action = torch.zeros(self.total_vocab, dtype=torch.bool, device=history.device)
        is_action[: self.pad_id] = True
        for _ in range(self.max_action_tokens):
            if not bool(remaining.gt(0).any()):
                break
            logits = self._logits(prefix, tokens, memory, pad)[:, -1].float()
            allowed = is_action[None] & (self.token_len[None] <= remaining[:, None])
            logits = logits.masked_fill(~allowed, float("-inf"))
            nxt = logits.argmax(-1)
            done = remaining.eq(0)
            nxt = torch.where(done, torch.full_like(nxt, self.eoa_id), nxt)
            remaining = remaining - torch.where(done, torch.zeros_like(nxt), self.token_len[nxt])
            chosen.append(nxt)
            tokens = torch.cat([tokens, nxt[:, None]], 1)
        seqs = torch.stack(chosen, 1).cpu().tolist() if chosen else [[] for _ in range(b)]
        return [[t for t in s if t < self.pad_id] for s in seqs]

    def predict(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                command: torch.Tensor) -> torch.Tensor:
        """``(B, num_poses, 3)`` poses from the decoded tokens (always finite, always the right length)."""
        poses = self.tokenizer.decode(self.generate(features, history, ego_state, command))
        return torch.from_numpy(poses).to(device=history.device, dtype=torch.float32)
