"""The ReCogDrive-style diffusion action decoder (a DiT over 8 action tokens, DDIM sampling).

    F (B, K, d_h) --Linear--> C (B, K, D)                      the cross-attention context
    mean-pool(C) | MLP(history 4x3) | Linear(noisy action_i [, CV pose_i])  --Linear(3D -> D)-->  token_i, i = 1..8
    timestep embedding + MLP(ego status: command one-hot, velocity, acceleration) = c  (drives adaLN-Zero)
    DiT blocks: even ones self-attention over the 8 tokens (RoPE), odd ones cross-attention to C;
    each: RMSNorm -> adaLN modulation -> attention (QK RMSNorm, RoPE) -> gated residual;
          RMSNorm -> modulation -> SwiGLU (hidden = D, biased) -> gated residual
    final adaLN RMSNorm -> MLP -> epsilon (B, 8, 3)

Trained with MSE on the noise; sampled with DDIM (deterministic from a seeded x_T, or ReCogDrive's
stochastic evaluation sampler), steps as ReCogDrive's ``p_mean_variance`` (see the scheduler).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from geovla_core import BackboneOutput, ValidationError

from .configuration_recogdrive import ReCogDriveConfig
from .processing_recogdrive import TrajectoryNormalizer, constant_velocity, ego_status
from .scheduling_recogdrive import DDIMScheduler


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class SwiGLU(nn.Module):
    """ReCogDrive's ``SwiGLUFFN``: one fused ``Linear(d, 2 h)`` (with bias), ``silu(a) * b``, ``Linear(h, d)``."""

    def __init__(self, d: int, hidden: int) -> None:
        super().__init__()
        self.w12, self.w3 = nn.Linear(d, 2 * hidden), nn.Linear(hidden, d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, b = self.w12(x).chunk(2, -1)
        return self.w3(F.silu(a) * b)


def rope(x: torch.Tensor, base: float) -> torch.Tensor:
    """Rotary position embedding over the sequence axis of ``(B, heads, L, head_dim)`` (rotate-half form)."""
    half = x.shape[-1] // 2
    freq = base ** (-torch.arange(half, device=x.device, dtype=torch.float32) / half)
    angle = torch.arange(x.shape[-2], device=x.device, dtype=torch.float32)[:, None] * freq[None]
    cos, sin = angle.cos().to(x.dtype), angle.sin().to(x.dtype)
    x1, x2 = x[..., :half], x[..., half:]
    return torch.cat([x1 * cos - x2 * sin, x1 * sin + x2 * cos], -1)


class DiTBlock(nn.Module):
    """One LightningDiT block of ReCogDrive: RMSNorm -> adaLN -> attention -> gate; RMSNorm -> adaLN -> SwiGLU -> gate.

    Attention as in its ``blocks/attention.py``: biased q/k/v/out projections, a per-head RMSNorm on q and k
    (QK norm), then RoPE over the 8 action positions on the queries always and on the keys in self-attention
    only (cross-attention keys are backbone tokens, which carry no action position).
    """

    def __init__(self, d: int, heads: int, ffn: int, cross: bool, rope_base: float) -> None:
        super().__init__()
        self.cross, self.heads, self.rope_base = cross, heads, rope_base
        head_dim = d // heads
        self.norm1 = nn.RMSNorm(d, eps=1e-6)
        self.norm2 = nn.RMSNorm(d, eps=1e-6)
        self.q, self.k, self.v = nn.Linear(d, d), nn.Linear(d, d), nn.Linear(d, d)
        self.q_norm, self.k_norm = nn.RMSNorm(head_dim, eps=1e-6), nn.RMSNorm(head_dim, eps=1e-6)
        self.out = nn.Linear(d, d)
        self.ffn = SwiGLU(d, ffn)
        self.ada = nn.Linear(d, 6 * d)
        nn.init.zeros_(self.ada.weight)  # adaLN-Zero: every block starts as the identity
        nn.init.zeros_(self.ada.bias)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        return x.view(b, n, self.heads, d // self.heads).transpose(1, 2)

    def _kv(self, src: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.k_norm(self._split(self.k(src))), self._split(self.v(src))

    def context_kv(self, ctx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Keys and values of the backbone context for a cross-attention block (None for self-attention).

        They depend on the context only, so one computation serves every noise draw of a training step and
        every DDIM step of a sampling call (the context has ~300 tokens against 8 action tokens: this is
        most of the decoder's cost).
        """
        return self._kv(ctx) if self.cross else None

    def forward(self, x: torch.Tensor, c: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor] | None,
                ctx_mask: torch.Tensor) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.ada(F.silu(c)).chunk(6, -1)
        h = _modulate(self.norm1(x), shift1, scale1)
        q = rope(self.q_norm(self._split(self.q(h))), self.rope_base)
        if self.cross:
            assert kv is not None
            k, v = kv
            mask = ctx_mask[:, None, None, :]  # (B, 1, 1, K) True where attended
        else:
            k, v = self._kv(h)
            k, mask = rope(k, self.rope_base), None
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        x = x + gate1[:, None] * self.out(a.transpose(1, 2).flatten(2))
        return x + gate2[:, None] * self.ffn(_modulate(self.norm2(x), shift2, scale2))


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]
    emb = torch.cat([args.cos(), args.sin()], -1)
    return F.pad(emb, (0, dim % 2))


class ReCogDriveDecoder(nn.Module):
    """``ActionDecoder``: DDIM diffusion over min-max normalised poses. ``feature_dim`` is the backbone's d_h.

    Besides the contract (``loss``, ``predict``) it exposes its stochastic denoising chain for RL
    (:meth:`rl_sample`, :meth:`rl_log_prob`, :meth:`rl_step_weights`; see ``geovla_core.recipe.rl``).
    """

    def __init__(self, config: ReCogDriveConfig, feature_dim: int) -> None:
        super().__init__()
        self.config = config
        self.num_poses, self.interval_s = config.num_poses, config.interval_s
        self.feature_dim = int(feature_dim)
        d = config.d_model
        self.feature_encoder = nn.Linear(self.feature_dim, d)
        self.history_mlp = nn.Sequential(nn.Linear(config.history_len * 3, d), nn.SiLU(), nn.Linear(d, d))
        # cv_anchor (geovla's addition, off in the original preset): each action token also sees the
        # constant-velocity pose at its time, normalised like the targets; on ~1k training scenes this lets a
        # small DiT denoise to centimetres rather than metres
        self.action_embed = nn.Linear(6 if config.cv_anchor else 3, d)
        # learned pose-index embedding (ReCogDrive's position_embedding, std 0.02)
        self.pose_embed = nn.Parameter(torch.zeros(config.num_poses, d))
        nn.init.normal_(self.pose_embed, std=0.02)
        self.fuse = nn.Linear(3 * d, d)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.status_mlp = nn.Sequential(nn.Linear(8, d), nn.SiLU(), nn.Linear(d, d))
        self.blocks = nn.ModuleList(
            DiTBlock(d, config.num_heads, config.swiglu_dim, cross=i % 2 == 1, rope_base=config.rope_base)
            for i in range(config.num_layers)
        )
        self.final_norm = nn.RMSNorm(d, eps=1e-6)
        self.final_ada = nn.Linear(d, 2 * d)
        nn.init.zeros_(self.final_ada.weight)
        nn.init.zeros_(self.final_ada.bias)
        self.head = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, 3))
        self.scheduler = DDIMScheduler(config.train_timesteps, config.inference_steps)
        self.normalizer = TrajectoryNormalizer(config)

    def _check(self, features: BackboneOutput, history: torch.Tensor) -> None:
        if features.hidden_states.shape[-1] != self.feature_dim:
            raise ValidationError(f"recogdrive decoder was built for backbone hidden size {self.feature_dim}, "
                                  f"got hidden states of size {features.hidden_states.shape[-1]}")
        if history.shape[1:] != (self.config.history_len, 3):
            raise ValidationError(f"recogdrive decoder expects history (B, {self.config.history_len}, 3), "
                                  f"got {tuple(history.shape)}")

    def _context(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                 command: torch.Tensor) -> tuple[torch.Tensor, ...]:
        dtype = self.fuse.weight.dtype
        ctx = self.feature_encoder(features.hidden_states.to(dtype))
        mask = features.attention_mask.bool()
        m = mask.unsqueeze(-1).to(dtype)
        pooled = (ctx * m).sum(1) / m.sum(1).clamp_min(1.0)
        hist = self.history_mlp(history.flatten(1).to(dtype) / self.config.history_scale)
        status = self.status_mlp(ego_status(ego_state.to(dtype), command, self.config.state_scale))
        if self.config.cv_anchor:
            anchor = self.normalizer.normalize(constant_velocity(ego_state.to(dtype), self.num_poses, self.interval_s))
        else:
            anchor = ctx.new_zeros((ctx.shape[0], self.num_poses, 0))
        return ctx, mask, pooled, hist, status, anchor

    def context_kv(self, ctx: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor] | None]:
        """Per-block context keys/values (see :meth:`DiTBlock.context_kv`)."""
        return [block.context_kv(ctx) for block in self.blocks]

    def denoise(self, x_t: torch.Tensor, t: torch.Tensor, kv: list, mask: torch.Tensor, pooled: torch.Tensor,
                hist: torch.Tensor, status: torch.Tensor, anchor: torch.Tensor) -> torch.Tensor:
        """Predicted noise ``(B, n, 3)`` for normalised noisy poses ``x_t`` at timesteps ``t`` ``(B,)``."""
        n = x_t.shape[1]
        tokens = self.fuse(torch.cat([pooled[:, None].expand(-1, n, -1), hist[:, None].expand(-1, n, -1),
                                      self.action_embed(torch.cat([x_t, anchor], -1))], -1)) + self.pose_embed[:n].to(x_t.dtype)
        c = self.time_mlp(timestep_embedding(t, self.config.d_model).to(tokens.dtype)) + status
        for block, block_kv in zip(self.blocks, kv):
            tokens = block(tokens, c, block_kv, mask)
        shift, scale = self.final_ada(F.silu(c)).chunk(2, -1)
        return self.head(_modulate(self.final_norm(tokens), shift, scale))

    def _conditioning(self, features, history, ego_state, command, repeats: int = 1) -> tuple:
        """``(kv, mask, pooled, hist, status, anchor)`` with every row repeated ``repeats`` times."""
        ctx, mask, pooled, hist, status, anchor = self._context(features, history, ego_state, command)
        kv = self.context_kv(ctx)
        if repeats > 1:
            kv = [None if p is None else tuple(t.repeat_interleave(repeats, 0) for t in p) for p in kv]
            mask, pooled, hist, status, anchor = (t.repeat_interleave(repeats, 0) for t in (mask, pooled, hist, status, anchor))
        return kv, mask, pooled, hist, status, anchor

    # --------------------------------------------------------------- the contract
    def loss(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
             command: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Epsilon-MSE at uniformly sampled timesteps (draws from torch's global RNG: seed it).

        Each sample gets ``noise_repeats`` independent (timestep, noise) draws that share its context, so a
        step on a small dataset sees more of the noise-level range for little extra cost. Targets are
        normalised, not clamped (as ReCogDrive's ``norm_odo``).
        """
        self._check(features, history)
        r = self.config.noise_repeats
        cond = self._conditioning(features, history, ego_state, command, r)
        x0 = self.normalizer.normalize(target.to(cond[2].dtype)).repeat_interleave(r, 0)
        noise = torch.randn_like(x0)
        t = torch.randint(0, self.config.train_timesteps, (x0.shape[0],), device=x0.device)
        eps = self.denoise(self.scheduler.add_noise(x0, noise, t), t, *cond)
        return F.mse_loss(eps, noise)

    def _eps(self, x: torch.Tensor, t: int, cond: tuple) -> torch.Tensor:
        tt = torch.full((x.shape[0],), t, device=x.device, dtype=torch.long)
        return self.denoise(x, tt, *cond).float()

    @torch.no_grad()
    def predict(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                command: torch.Tensor) -> torch.Tensor:
        """DDIM sampling with the configured ``sampler``; the output is clipped to the target ranges.

        ``deterministic``: eta 0 from the seeded ``x_T`` (times ``initial_noise_scale``), the same for every
        call and sample. ``stochastic`` (ReCogDrive's evaluation sampler): a fresh ``x_T`` per call from
        torch's global RNG (seed it for a reproducible run), eta 1, step noise clipped to
        ``+-eval_noise_clip``, std at least ``eval_std_floor``. A sample whose chain diverged (non-finite) is
        returned as all-NaN poses: an invalid plan for the scorer, never a made-up one.
        """
        self._check(features, history)
        cfg = self.config
        cond = self._conditioning(features, history, ego_state, command)
        b, device = history.shape[0], history.device
        if cfg.sampler == "stochastic":
            x = torch.randn((b, self.num_poses, 3)).to(device)
        else:
            gen = torch.Generator().manual_seed(cfg.sample_seed)
            noise = torch.randn((1, self.num_poses, 3), generator=gen) * float(cfg.initial_noise_scale)
            x = noise.to(device).expand(b, -1, -1).contiguous()
        for t in self.scheduler.timesteps.tolist():
            eps = self._eps(x, t, cond)
            if cfg.sampler == "stochastic":
                x = self.scheduler.sample(eps, t, x, eta=1.0, std_floor=cfg.eval_std_floor, noise_clip=cfg.eval_noise_clip)
            else:
                x = self.scheduler.step(eps, t, x)
        out = self.normalizer.denormalize(x).float()
        bad = ~torch.isfinite(out).flatten(1).all(1)
        return out.masked_fill(bad[:, None, None], float("nan"))

    # --------------------------------------------------------------- RL (DiffGRPO)
    @torch.no_grad()
    def rl_sample(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                  command: torch.Tensor, group: int, std_floor: float = 0.04,
                  noise_clip: float = 5.0) -> tuple[torch.Tensor, torch.Tensor]:
        """``group`` stochastic chains per sample (eta 1, std >= ``std_floor``, noise clipped to
        ``+-noise_clip``, the last state clipped to [-1, 1]), rows of a sample adjacent.

        Returns ``(poses (B G, n, 3), chains (B G, K + 1, n, 3))`` with the chains in normalised space.
        """
        self._check(features, history)
        cond = self._conditioning(features, history, ego_state, command, group)
        x = torch.randn((history.shape[0] * group, self.num_poses, 3)).to(history.device)
        chain = [x]
        steps = self.scheduler.timesteps.tolist()
        for i, t in enumerate(steps):
            x = self.scheduler.sample(self._eps(x, t, cond), t, x, eta=1.0, std_floor=std_floor, noise_clip=noise_clip)
            if i == len(steps) - 1:
                x = x.clamp(-1.0, 1.0)
            chain.append(x)
        return self.normalizer.denormalize(x).float(), torch.stack(chain, 1)

    def rl_log_prob(self, features: BackboneOutput, history: torch.Tensor, ego_state: torch.Tensor,
                    command: torch.Tensor, chains: torch.Tensor, std_floor: float = 0.1) -> torch.Tensor:
        """``(N, K)`` per-step log-probabilities of ``chains`` (``(N, K + 1, n, 3)``, ``N`` a multiple of B)
        under this policy: Gaussian with the step's mean and std (at least ``std_floor``), averaged over
        poses and dimensions and clamped to [-5, 2] (ReCogDrive's ``get_logprobs`` / ``flat_step_logprob``)."""
        group = chains.shape[0] // history.shape[0]
        cond = self._conditioning(features, history, ego_state, command, group)
        out = []
        for i, t in enumerate(self.scheduler.timesteps.tolist()):
            x_t, x_next = chains[:, i], chains[:, i + 1]
            mean, std, _ = self.scheduler.mean_std(self._eps(x_t, t, cond), t, x_t, eta=1.0)
            std = max(std, std_floor)
            logp = -((x_next - mean) ** 2) / (2 * std ** 2) - math.log(std) - 0.5 * math.log(2 * math.pi)
            out.append(logp.mean((1, 2)))
        return torch.stack(out, 1).clamp(-5.0, 2.0)

    def rl_step_weights(self, steps: int, gamma: float = 0.6) -> torch.Tensor:
        """DiffGRPO's per-step advantage weights ``gamma^(K - k - 1)`` (the last denoising step weighs 1)."""
        return gamma ** (steps - torch.arange(steps, dtype=torch.float32) - 1)
