"""DynVLA's dynamics tokenizer: frame transitions -> discrete ego and environment dynamics codes.

For a transition ``O_a -> O_b`` (bird's-eye occupancy frames, see :mod:`.processing_dynamics`)::

    patches(O_a) | patches(O_b) | 4 ego queries | 4 env queries --Transformer encoder--> query outputs
    ego outputs --VQ (ego codebook, 64 x 32)--> 4 ego codes;  env outputs --VQ (env codebook)--> 4 env codes
    patches(O_a) | quantised codes --Transformer--> reconstruction of O_b     (conditioned on the current state)
    quantised ego codes --Linear--> the ground-truth ego action of the transition   (ego regulariser)

Loss: reconstruction BCE + VQ codebook and commitment terms (straight-through) + ego-action MSE. The two
codebooks are separate, so ego and environment dynamics are written with different tokens.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F


@dataclass
class DynamicsTokenizerConfig:
    frame_size: int = 32
    channels: int = 2
    patch: int = 8
    d_model: int = 64
    layers: int = 2
    heads: int = 4
    queries: int = 4  # per codebook and transition (DynVLA: 4 ego + 4 environment)
    codes: int = 64  # per codebook
    code_dim: int = 32
    commitment: float = 0.25
    action_weight: float = 1.0
    action_scale: tuple[float, float, float] = (10.0, 2.0, 0.2)  # m, m, rad: ego actions divided by this


class VectorQuantizer(nn.Module):
    def __init__(self, codes: int, dim: int) -> None:
        super().__init__()
        self.codebook = nn.Embedding(codes, dim)
        nn.init.uniform_(self.codebook.weight, -1.0 / codes, 1.0 / codes)

    def forward(self, z: torch.Tensor, commitment: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(quantised (straight-through), ids, VQ loss)``."""
        d = (z.pow(2).sum(-1, keepdim=True) - 2 * z @ self.codebook.weight.T + self.codebook.weight.pow(2).sum(-1))
        ids = d.argmin(-1)
        q = self.codebook(ids)
        loss = F.mse_loss(q, z.detach()) + commitment * F.mse_loss(z, q.detach())
        return z + (q - z).detach(), ids, loss


class DynamicsTokenizer(nn.Module):
    def __init__(self, config: DynamicsTokenizerConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or DynamicsTokenizerConfig()
        n_patch = (c.frame_size // c.patch) ** 2
        self.n_patch = n_patch
        self.patch_in = nn.Linear(c.channels * c.patch * c.patch, c.d_model)
        self.pos = nn.Parameter(torch.randn(2 * n_patch, c.d_model) * 0.02)
        self.queries = nn.Parameter(torch.randn(2 * c.queries, c.d_model) * 0.02)  # ego first, then env

        def encoder() -> nn.TransformerEncoder:
            layer = nn.TransformerEncoderLayer(c.d_model, c.heads, 4 * c.d_model, 0.0, batch_first=True, norm_first=True)
            return nn.TransformerEncoder(layer, c.layers, enable_nested_tensor=False)

        self.encoder, self.decoder = encoder(), encoder()
        self.to_code = nn.Linear(c.d_model, c.code_dim)
        self.from_code = nn.Linear(c.code_dim, c.d_model)
        self.ego_vq, self.env_vq = VectorQuantizer(c.codes, c.code_dim), VectorQuantizer(c.codes, c.code_dim)
        self.patch_out = nn.Linear(c.d_model, c.channels * c.patch * c.patch)
        self.action_head = nn.Linear(c.queries * c.code_dim, 3)

    def _patches(self, frames: torch.Tensor) -> torch.Tensor:
        c = self.config
        b = frames.shape[0]
        p = frames.unfold(2, c.patch, c.patch).unfold(3, c.patch, c.patch)  # (B, C, gh, gw, p, p)
        return p.permute(0, 2, 3, 1, 4, 5).reshape(b, -1, c.channels * c.patch * c.patch)

    def _unpatch(self, patches: torch.Tensor) -> torch.Tensor:
        c = self.config
        g = c.frame_size // c.patch
        b = patches.shape[0]
        x = patches.view(b, g, g, c.channels, c.patch, c.patch).permute(0, 3, 1, 4, 2, 5)
        return x.reshape(b, c.channels, c.frame_size, c.frame_size)

    def quantise(self, before: torch.Tensor, after: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Transitions ``(B, C, H, W) -> (B, C, H, W)``: quantised codes ``(B, 2q, code_dim)``, ids ``(B, 2q)``
        (ego ids first, each in ``[0, codes)`` of its own codebook) and the VQ loss."""
        c = self.config
        b = before.shape[0]
        x = torch.cat([self.patch_in(self._patches(before)), self.patch_in(self._patches(after))], 1) + self.pos
        h = self.encoder(torch.cat([x, self.queries.expand(b, -1, -1)], 1))[:, -2 * c.queries:]
        z = self.to_code(h)
        q_ego, id_ego, l_ego = self.ego_vq(z[:, : c.queries], c.commitment)
        q_env, id_env, l_env = self.env_vq(z[:, c.queries:], c.commitment)
        return torch.cat([q_ego, q_env], 1), torch.cat([id_ego, id_env], 1), l_ego + l_env

    def reconstruct(self, before: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """Logits of ``O_b`` from the current frame and the quantised codes."""
        x = self.patch_in(self._patches(before)) + self.pos[: self.n_patch]
        h = self.decoder(torch.cat([x, self.from_code(codes)], 1))[:, : self.n_patch]
        return self._unpatch(self.patch_out(h))

    def loss(self, frames: torch.Tensor, actions: torch.Tensor) -> dict[str, torch.Tensor]:
        """``frames`` ``(B, T + 1, C, H, W)``, ``actions`` ``(B, T, 3)``: the losses over all T transitions."""
        b, t1 = frames.shape[:2]
        before, after = frames[:, :-1].flatten(0, 1), frames[:, 1:].flatten(0, 1)
        codes, _, vq = self.quantise(before, after)
        recon = F.binary_cross_entropy_with_logits(self.reconstruct(before, codes), after)
        scale = torch.tensor(self.config.action_scale, dtype=actions.dtype, device=actions.device)
        pred = self.action_head(codes[:, : self.config.queries].flatten(1))
        act = F.mse_loss(pred, (actions / scale).flatten(0, 1))
        total = recon + vq + self.config.action_weight * act
        return {"loss": total, "reconstruction": recon, "vq": vq, "ego_action": act}

    @torch.no_grad()
    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """``(B, T + 1, C, H, W)`` frames -> ``(B, T * 2q)`` code ids, per transition ego then environment."""
        b = frames.shape[0]
        _, ids, _ = self.quantise(frames[:, :-1].flatten(0, 1), frames[:, 1:].flatten(0, 1))
        return ids.view(b, -1)


def fit_dynamics_tokenizer(tokenizer: DynamicsTokenizer, frames: torch.Tensor, actions: torch.Tensor,
                           steps: int = 200, batch_size: int = 32, lr: float = 1e-3, seed: int = 0) -> list[float]:
    """Train the tokenizer on ``(N, T + 1, C, H, W)`` frames and ``(N, T, 3)`` ego actions; the losses."""
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.AdamW(tokenizer.parameters(), lr=lr)
    tokenizer.train()
    history = []
    for _ in range(steps):
        idx = torch.randint(0, frames.shape[0], (min(batch_size, frames.shape[0]),), generator=gen)
        out = tokenizer.loss(frames[idx], actions[idx])
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        history.append(float(out["loss"].detach()))
    tokenizer.eval()
    return history
