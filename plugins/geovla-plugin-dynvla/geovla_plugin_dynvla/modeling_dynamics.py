"""DynVLA's dynamics tokenizer: adjacent camera frames -> discrete ego and environment dynamics codes.

For a transition ``t -> t+1`` (front-camera frames ``I``, bird's-eye maps ``M``; see :mod:`.processing_dynamics`)::

    patches(I_t) | patches(I_t+1) | 4 ego queries | 4 env queries --dynamics encoder--> query outputs
    ego outputs --VQ (ego codebook, 64 x 32)--> 4 ego codes;  env outputs --VQ (env codebook, 64 x 32)--> 4 env codes
    quantised ego codes --Linear--> the ground-truth ego action of the transition      (ego regulariser)
    patches(I_t) | all codes --image decoder--> I_t+1      (the future image, conditioned on the current one)
    patches(M_t) | all codes --BEV decoder--> M_t+1        (the future bird's-eye map, conditioned on the current one)

Loss: image MSE + BEV BCE + VQ codebook and commitment terms (straight-through) + ego-action MSE. The
two codebooks are separate, so ego and environment dynamics are written with different tokens. Only the
encoder and the codebooks make the planner's training targets (:meth:`DynamicsTokenizer.encode`); the
decoders exist to train them. Nothing here runs at inference: the planner generates the codes itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from geovla_core import ValidationError


@dataclass
class DynamicsTokenizerConfig:
    image_size: tuple[int, int] = (32, 64)  # (H, W) of the rendered front-camera frames
    image_patch: int = 8
    bev_size: int = 32
    bev_channels: int = 2  # drivable area, agents
    bev_patch: int = 8
    d_model: int = 64
    layers: int = 2
    heads: int = 4
    queries: int = 4  # per codebook and transition (DynVLA: 4 ego + 4 environment)
    codes: int = 64  # per codebook (DynVLA: 64)
    code_dim: int = 32  # DynVLA: 32
    commitment: float = 0.25
    image_weight: float = 1.0
    bev_weight: float = 1.0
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


def _patches(x: torch.Tensor, p: int) -> torch.Tensor:
    """``(B, C, H, W)`` -> ``(B, (H/p)(W/p), C p p)``, row-major patches."""
    b, c = x.shape[:2]
    t = x.unfold(2, p, p).unfold(3, p, p)  # (B, C, gh, gw, p, p)
    return t.permute(0, 2, 3, 1, 4, 5).reshape(b, -1, c * p * p)


def _unpatch(x: torch.Tensor, p: int, c: int, h: int, w: int) -> torch.Tensor:
    b = x.shape[0]
    t = x.view(b, h // p, w // p, c, p, p).permute(0, 3, 1, 4, 2, 5)
    return t.reshape(b, c, h, w)


def _encoder(c: DynamicsTokenizerConfig) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(c.d_model, c.heads, 4 * c.d_model, 0.0, batch_first=True, norm_first=True)
    return nn.TransformerEncoder(layer, c.layers, enable_nested_tensor=False)


class DynamicsTokenizer(nn.Module):
    def __init__(self, config: DynamicsTokenizerConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or DynamicsTokenizerConfig()
        h, w = c.image_size
        if h % c.image_patch or w % c.image_patch or c.bev_size % c.bev_patch:
            raise ValidationError(f"dynamics tokenizer: frame sizes {c.image_size} / {c.bev_size} are not multiples of "
                             f"their patch sizes {c.image_patch} / {c.bev_patch}")
        self.n_img = (h // c.image_patch) * (w // c.image_patch)
        self.n_bev = (c.bev_size // c.bev_patch) ** 2
        d = c.d_model
        self.image_in = nn.Linear(3 * c.image_patch ** 2, d)
        self.bev_in = nn.Linear(c.bev_channels * c.bev_patch ** 2, d)
        self.encoder_pos = nn.Parameter(torch.randn(2 * self.n_img, d) * 0.02)  # I_t patches, then I_t+1 patches
        self.ego_queries = nn.Parameter(torch.randn(c.queries, d) * 0.02)
        self.env_queries = nn.Parameter(torch.randn(c.queries, d) * 0.02)
        self.encoder = _encoder(c)
        self.to_code = nn.Linear(d, c.code_dim)
        self.ego_vq, self.env_vq = VectorQuantizer(c.codes, c.code_dim), VectorQuantizer(c.codes, c.code_dim)
        self.action_head = nn.Linear(c.queries * c.code_dim, 3)
        self.from_code = nn.Linear(c.code_dim, d)
        self.code_pos = nn.Parameter(torch.randn(2 * c.queries, d) * 0.02)  # which query (ego or env) a code is
        self.image_decoder, self.bev_decoder = _encoder(c), _encoder(c)
        self.image_pos = nn.Parameter(torch.randn(self.n_img, d) * 0.02)
        self.bev_pos = nn.Parameter(torch.randn(self.n_bev, d) * 0.02)
        self.image_out = nn.Linear(d, 3 * c.image_patch ** 2)
        self.bev_out = nn.Linear(d, c.bev_channels * c.bev_patch ** 2)

    # ------------------------------------------------------------------ the encoder
    def quantise(self, before: torch.Tensor, after: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Image transitions ``(B, 3, H, W) -> (B, 3, H, W)``: quantised codes ``(B, 2q, code_dim)``, ids
        ``(B, 2q)`` (the q ego ids first, each in ``[0, codes)`` of its own codebook) and the VQ loss."""
        c = self.config
        b = before.shape[0]
        p = c.image_patch
        x = torch.cat([self.image_in(_patches(before, p)), self.image_in(_patches(after, p))], 1) + self.encoder_pos
        queries = torch.cat([self.ego_queries, self.env_queries]).expand(b, -1, -1)
        z = self.to_code(self.encoder(torch.cat([x, queries], 1))[:, -2 * c.queries:])
        q_ego, id_ego, l_ego = self.ego_vq(z[:, : c.queries], c.commitment)
        q_env, id_env, l_env = self.env_vq(z[:, c.queries:], c.commitment)
        return torch.cat([q_ego, q_env], 1), torch.cat([id_ego, id_env], 1), l_ego + l_env

    # ------------------------------------------------------------------ the decoders
    def _decode(self, decoder: nn.TransformerEncoder, current: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        n = current.shape[1]
        return decoder(torch.cat([current, self.from_code(codes) + self.code_pos], 1))[:, :n]

    def reconstruct_image(self, current: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """The future frame ``(B, 3, H, W)`` in [0, 1] from the current frame and the quantised codes."""
        c = self.config
        x = self.image_in(_patches(current, c.image_patch)) + self.image_pos
        out = self.image_out(self._decode(self.image_decoder, x, codes))
        return torch.sigmoid(_unpatch(out, c.image_patch, 3, *c.image_size))

    def reconstruct_bev(self, current: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """Logits ``(B, C, S, S)`` of the future bird's-eye map from the current map and the quantised codes."""
        c = self.config
        x = self.bev_in(_patches(current, c.bev_patch)) + self.bev_pos
        out = self.bev_out(self._decode(self.bev_decoder, x, codes))
        return _unpatch(out, c.bev_patch, c.bev_channels, c.bev_size, c.bev_size)

    def ego_action(self, codes: torch.Tensor) -> torch.Tensor:
        """The ego action ``(B, 3)`` (in ``action_scale`` units) read from the quantised ego codes alone."""
        return self.action_head(codes[:, : self.config.queries].flatten(1))

    # ------------------------------------------------------------------ training
    def _check(self, images: torch.Tensor, bev: torch.Tensor | None, actions: torch.Tensor | None) -> None:
        c = self.config
        if images.ndim != 5 or images.shape[2:] != (3, *c.image_size) or images.shape[1] < 2:
            raise ValidationError(f"dynamics tokenizer: images must be (B, T + 1, 3, {c.image_size[0]}, {c.image_size[1]}) "
                             f"with T >= 1, got {tuple(images.shape)}")
        b, t1 = images.shape[:2]
        if bev is not None and bev.shape != (b, t1, c.bev_channels, c.bev_size, c.bev_size):
            raise ValidationError(f"dynamics tokenizer: bev must be {(b, t1, c.bev_channels, c.bev_size, c.bev_size)}, "
                             f"got {tuple(bev.shape)}")
        if actions is not None and actions.shape != (b, t1 - 1, 3):
            raise ValidationError(f"dynamics tokenizer: actions must be {(b, t1 - 1, 3)}, got {tuple(actions.shape)}")

    def loss(self, images: torch.Tensor, bev: torch.Tensor, actions: torch.Tensor) -> dict[str, torch.Tensor]:
        """``images`` ``(B, T + 1, 3, H, W)``, ``bev`` ``(B, T + 1, C, S, S)``, ``actions`` ``(B, T, 3)``: the
        losses over all ``B T`` transitions."""
        self._check(images, bev, actions)
        c = self.config
        codes, _, vq = self.quantise(images[:, :-1].flatten(0, 1), images[:, 1:].flatten(0, 1))
        image = F.mse_loss(self.reconstruct_image(images[:, :-1].flatten(0, 1), codes), images[:, 1:].flatten(0, 1))
        bev_loss = F.binary_cross_entropy_with_logits(self.reconstruct_bev(bev[:, :-1].flatten(0, 1), codes),
                                                      bev[:, 1:].flatten(0, 1))
        scale = torch.tensor(c.action_scale, dtype=actions.dtype, device=actions.device)
        act = F.mse_loss(self.ego_action(codes), (actions / scale).flatten(0, 1))
        total = c.image_weight * image + c.bev_weight * bev_loss + vq + c.action_weight * act
        return {"loss": total, "image": image, "bev": bev_loss, "vq": vq, "ego_action": act}

    @torch.no_grad()
    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, T + 1, 3, H, W)`` frames -> ``(B, T * 2q)`` code ids, per transition the ego ids then the env ids."""
        self._check(images, None, None)
        b = images.shape[0]
        _, ids, _ = self.quantise(images[:, :-1].flatten(0, 1), images[:, 1:].flatten(0, 1))
        return ids.view(b, -1)


def fit_dynamics_tokenizer(tokenizer: DynamicsTokenizer, images: torch.Tensor, bev: torch.Tensor,
                           actions: torch.Tensor, steps: int = 200, batch_size: int = 32, lr: float = 1e-3,
                           seed: int = 0) -> list[float]:
    """Train the tokenizer on ``(N, T + 1, 3, H, W)`` images, ``(N, T + 1, C, S, S)`` maps and ``(N, T, 3)``
    ego actions; the loss of every step."""
    tokenizer._check(images, bev, actions)
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.AdamW(tokenizer.parameters(), lr=lr)
    tokenizer.train()
    history = []
    for _ in range(steps):
        idx = torch.randint(0, images.shape[0], (min(batch_size, images.shape[0]),), generator=gen)
        out = tokenizer.loss(images[idx], bev[idx], actions[idx])
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        history.append(float(out["loss"].detach()))
    tokenizer.eval()
    return history
