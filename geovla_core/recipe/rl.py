"""The RL stage: group-relative policy optimisation of a planner's decoder against a reward (the PDM score).

    result = reinforce(planner, plan_dataset, reward_fn, config, "runs/rl")

For every step, ``scenes_per_step`` planning samples are drawn; the decoder samples ``group`` plans for
each (``decoder.rl_sample``), ``reward_fn(indices, poses)`` scores them (the CLI passes geovla's PDM
scorer, :class:`geovla_core.scoring.reward.PDMSReward`), rewards are normalised within each scene's group
(``A = (r - mean) / (std + eps)``), and the decoder follows the clipped policy-gradient loss

    L = -mean(min(rho A_k, clip(rho, 1 - c, 1 + c) A_k)) + bc_weight L_BC + kl_weight KL,
    rho = exp(log pi(a_k) - log pi_old(a_k)),  A_k = A * w_k

where ``k`` runs over the steps of a sample (denoising steps of a diffusion chain with DiffGRPO's weights
``w_k = gamma^(K - k - 1)``, or the tokens of a token decoder with ``w_k = 1``). The anchors tie it to the
stage-2 policy, a frozen copy taken at the start: ``L_BC`` is the negative log-likelihood under the
current policy of samples drawn from the stage-2 policy (ReCogDrive's DiffGRPO), ``KL`` the k3 estimator
of KL(pi || pi_stage2) on the current samples (DynVLA's RFT). The backbone (the VLM) stays frozen.

A decoder takes part by offering::

    rl_sample(features, history, ego_state, command, group, **sample) -> (poses (B G, n, 3), actions)
    rl_log_prob(features, history, ego_state, command, actions, **log_prob) -> (B G, K) log-probabilities
    rl_step_weights(K, gamma) -> (K,)          # optional; uniform weights without it

Presets: ``diffgrpo`` (ReCogDrive: 8 chains, sampling std floor 0.04, noise clip 5, log-prob std floor 0.1,
gamma 0.6, clip 0.2, BC weight 0.1) and ``grpo`` (DynVLA's RFT: 8 samples, clip 0.2, KL weight 1e-3).
Checkpoints (``checkpoint_every``) and ``resume=True`` continue a killed run to the same weights, as in
stage 2. Under ``torchrun`` every rank takes its share of each step's scenes and gradients are averaged.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch

from ..errors import ConfigError, ValidationError
from ..planner import check_planner
from .checkpoint import latest_checkpoint, restore_decoder_run, rng_state, save_checkpoint
from .config import OptimSettings
from ..seeding import derive_seed, isolated_rng
from .distributed import all_reduce_sum, init_distributed, shutdown
from .lora import FrozenParameterError, fingerprint
from .optim import build_optimizer, build_scheduler, clip_gradients
from .runlog import RunLog
from .plan_samples import PlanContext, encode_samples, planner_dataset
from .progress import progress_bar

#: reward_fn(dataset indices (one per sampled plan), poses (N, n, 3)) -> rewards (N,), invalid plans scoring 0
RewardFn = Callable[[Sequence[int], np.ndarray], np.ndarray]
Callback = Callable[[int, dict[str, Any]], None]

PRESETS: dict[str, dict[str, Any]] = {
    "diffgrpo": dict(group=8, clip=0.2, bc_weight=0.1, kl_weight=0.0, step_gamma=0.6,
                     sample={"std_floor": 0.04, "noise_clip": 5.0}, log_prob={"std_floor": 0.1}),
    "grpo": dict(group=8, clip=0.2, bc_weight=0.0, kl_weight=1e-3, step_gamma=None, sample={}, log_prob={}),
}


@dataclass
class RLConfig:
    preset: Optional[str] = None  # "diffgrpo" or "grpo": their values under whatever is set explicitly
    seed: int = 0
    steps: int = 50  # optimiser steps (rollouts x inner_steps)
    scenes_per_step: int = 4  # global: split over ranks
    group: int = 8  # samples per scene
    inner_steps: int = 1  # updates per rollout (the clip acts from the second on)
    clip: float = 0.2
    bc_weight: float = 0.0
    kl_weight: float = 0.0
    adv_eps: float = 1e-8
    step_gamma: Optional[float] = None  # per-step advantage weights gamma^(K-k-1) (decoders with rl_step_weights)
    sample: dict[str, Any] = field(default_factory=dict)  # extra keyword arguments of decoder.rl_sample
    log_prob: dict[str, Any] = field(default_factory=dict)  # extra keyword arguments of decoder.rl_log_prob
    device: str = "auto"
    log_every: int = 1
    progress: bool = True
    checkpoint_every: int = 0
    keep_checkpoints: int = 2
    save_planner: bool = True
    optim: OptimSettings = field(default_factory=lambda: OptimSettings(
        lr=1e-5, weight_decay=0.0, betas=[0.9, 0.95], warmup_steps=0, grad_clip=1.0))

    def validate(self) -> RLConfig:
        checks = [(self.preset in (None, *PRESETS), f"preset must be one of {sorted(PRESETS)}"),
                  (self.steps >= 1, "steps must be >= 1"),
                  (self.scenes_per_step >= 1, "scenes_per_step must be >= 1"),
                  (self.group >= 2, "group must be >= 2 (advantages are relative to the group)"),
                  (self.inner_steps >= 1, "inner_steps must be >= 1"),
                  (0 < self.clip < 1, "clip must be in (0, 1)"),
                  (self.bc_weight >= 0 and self.kl_weight >= 0, "bc_weight and kl_weight must be >= 0"),
                  (self.checkpoint_every >= 0, "checkpoint_every must be >= 0"),
                  (self.keep_checkpoints >= 1, "keep_checkpoints must be >= 1"),
                  (self.optim.lr > 0, "optim.lr must be positive"),
                  (self.optim.grad_accum == 1, "optim.grad_accum is not supported in RL")]
        problems = [msg for ok, msg in checks if not ok]
        if problems:
            raise ConfigError("invalid RL config: " + "; ".join(problems))
        return self


def load_rl_config(source: Any = None, overrides: Sequence[str] = ()) -> RLConfig:
    """A validated :class:`RLConfig` from a YAML path, dict or config plus dotlist overrides; a ``preset``
    supplies its values for every field the source does not set (:func:`geovla_core.config.load_config`)."""
    from ..config import load_config

    named = load_config(RLConfig, source, overrides=overrides)  # validated: the preset is a known one
    if named.preset is None or isinstance(source, RLConfig):
        return named
    return load_config(RLConfig, PRESETS[named.preset], source, overrides=overrides)


@dataclass
class RLResult:
    planner: Any
    history: list[dict[str, Any]]
    steps: int
    reward_samples_per_s: float  # plans scored per second of reward time
    planner_dir: Path | None = None


def check_rl_decoder(decoder: Any) -> None:
    missing = [m for m in ("rl_sample", "rl_log_prob") if not callable(getattr(decoder, m, None))]
    if missing:
        raise ValidationError(f"decoder {type(decoder).__name__} cannot be trained with RL: it lacks "
                              f"{', '.join(missing)} (see geovla_core.recipe.rl)")


def group_advantages(rewards: torch.Tensor, group: int, eps: float = 1e-8) -> torch.Tensor:
    """``(B G,)`` rewards -> advantages normalised within each scene's group of ``group`` samples."""
    r = rewards.view(-1, group)
    return ((r - r.mean(1, keepdim=True)) / (r.std(1, keepdim=True) + eps)).view(-1)


def clipped_pg_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor,
                    clip: float) -> tuple[torch.Tensor, torch.Tensor]:
    """PPO/GRPO clipped surrogate (to minimise) and the fraction of clipped ratios."""
    ratio = (logp - old_logp).exp()
    loss = -torch.minimum(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv).mean()
    return loss, ((ratio < 1 - clip) | (ratio > 1 + clip)).float().mean()


def _weights_key(module: torch.nn.Module) -> str:
    h = hashlib.sha256()
    for k, v in sorted(module.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def reinforce(planner: Any, dataset: Sequence[Any], reward_fn: RewardFn, config: Any = None,
              output_dir: str | Path = "runs/rl", *, resume: bool = False,
              callbacks: Sequence[Callback] = ()) -> RLResult:
    """RL fine-tuning of ``planner.decoder`` from its current (stage-2) weights; the backbone stays frozen.

    Writes ``metrics.jsonl``, ``rl_summary.json``, ``checkpoints/`` and ``planner/`` (rank 0 only).
    """
    cfg = config.validate() if isinstance(config, RLConfig) else load_rl_config(config)
    check_planner(planner)
    dataset = planner_dataset(dataset, planner)  # with the earlier frames of a planner that reads them
    check_rl_decoder(planner.decoder)
    dist = init_distributed(cfg.device)
    try:
        # sampling noise and scene order in generators of their own (the global state is restored after);
        # each rank draws its own noise
        with isolated_rng(cfg.seed if dist.rank == 0 else derive_seed(cfg.seed, "rl-rank", dist.rank)):
            return _reinforce(planner, dataset, reward_fn, cfg, output_dir, resume, callbacks, dist)
    finally:
        shutdown(dist)


def _reinforce(planner, dataset, reward_fn, cfg: RLConfig, output_dir, resume, callbacks, dist) -> RLResult:
    backbone, decoder = planner.backbone, planner.decoder
    device = dist.device
    out = Path(output_dir)
    if dist.is_main:
        out.mkdir(parents=True, exist_ok=True)
    backbone.to(device).eval().requires_grad_(False)
    decoder.to(device).eval()  # no dropout: old and new log-probabilities come from the same function
    backbone_ids = {id(p) for p in backbone.parameters()}
    if any(id(p) in backbone_ids for p in decoder.parameters()):
        raise FrozenParameterError("the decoder shares parameters with the frozen backbone")
    decoder.requires_grad_(True)
    named = [(n, p) for n, p in decoder.named_parameters()]
    before = fingerprint(backbone, skip_lora=False)
    reference = copy.deepcopy(decoder).requires_grad_(False).eval()  # the stage-2 policy, for the anchors
    ref_key = _weights_key(reference)

    prompt = getattr(planner, "prompts", None)
    prompt_one = (lambda x: prompt([x])[0]) if callable(prompt) else \
        (lambda x: planner.prompt_builder(x.history, x.ego_state, x.command))
    ctx = PlanContext(dataset, prompt_one, int(decoder.num_poses))
    n = len(ctx)
    if cfg.scenes_per_step % dist.world_size:
        raise ConfigError(f"RL: scenes_per_step {cfg.scenes_per_step} is not divisible by {dist.world_size} ranks")
    per_rank = cfg.scenes_per_step // dist.world_size

    optimizer = build_optimizer(named, cfg.optim)
    scheduler = build_scheduler(optimizer, cfg.optim, cfg.steps)
    rng = np.random.default_rng(cfg.seed)  # scene order: the same on every rank
    order: list[int] = []
    start = 0
    ck_dir = out / "checkpoints"
    run_key = {"data": ctx.data_key, "reference": ref_key, "steps": cfg.steps, "seed": cfg.seed,
               "scenes_per_step": cfg.scenes_per_step, "group": cfg.group, "world_size": dist.world_size}
    if resume:
        ck = latest_checkpoint(ck_dir)
        if ck is not None:
            start, order = restore_decoder_run(ck, run_key, decoder, optimizer, scheduler, rng,
                                               run_name="RL", rank=dist.rank)
    log = RunLog(out / "metrics.jsonl", dist.is_main, False, resume_step=start if resume else None)
    reward_time, reward_count = 0.0, 0
    rollout: dict[str, Any] | None = None
    with progress_bar(cfg.progress and dist.is_main, cfg.steps, "rl") as bar:
        bar.update(start)
        for step in range(start, cfg.steps):
            if rollout is None or step % cfg.inner_steps == 0:
                if len(order) < cfg.scenes_per_step:
                    order += rng.permutation(n).tolist()
                idx, order = order[: cfg.scenes_per_step], order[cfg.scenes_per_step:]
                mine = idx[dist.rank * per_rank:(dist.rank + 1) * per_rank]
                rollout = _rollout(planner, dataset, ctx, mine, decoder, reference, reward_fn, cfg, device)
                reward_time += rollout.pop("reward_s")
                reward_count += len(mine) * cfg.group
            loss, parts = _loss(decoder, rollout, cfg)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if dist.enabled:
                for _, p in named:
                    if p.grad is not None:
                        p.grad.copy_(all_reduce_sum(p.grad) / dist.world_size)
            grad_norm = clip_gradients([p for _, p in named], cfg.optim.grad_clip)
            optimizer.step()
            scheduler.step()
            reward = torch.tensor([float(rollout["rewards"].sum()), float(rollout["rewards"].numel())])
            if dist.enabled:
                reward = all_reduce_sum(reward)
            record = {"step": step + 1, "loss": float(loss.detach()), "reward_mean": float(reward[0] / reward[1]),
                      **parts, "lr": optimizer.param_groups[0]["lr"], "grad_norm": grad_norm,
                      "reward_samples_per_s": reward_count / max(reward_time, 1e-9)}
            if not math.isfinite(record["loss"]):
                raise ValidationError(f"RL: the loss is {record['loss']} at step {step + 1}")
            if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
                log.log(record)
            at_rollout_end = (step + 1) % cfg.inner_steps == 0
            if cfg.checkpoint_every and (step + 1) % cfg.checkpoint_every == 0 and step + 1 < cfg.steps:
                if not at_rollout_end:
                    raise ConfigError("RL: checkpoint_every must be a multiple of inner_steps")
                states = [rng_state()]
                if dist.enabled:
                    from .distributed import all_gather_object

                    states = all_gather_object(states[0])
                if dist.is_main:
                    meta = {**run_key, "order": order, "numpy_generator": rng.bit_generator.state}
                    save_checkpoint(ck_dir, step + 1, {k: p.detach() for k, p in named}, optimizer, scheduler,
                                    states, meta, keep=cfg.keep_checkpoints)
            for cb in callbacks:
                cb(step + 1, record)
            bar.update(1)
            bar.set_postfix(reward=f"{record['reward_mean']:.3f}")
    log.close()
    decoder.eval()
    after = fingerprint(backbone, skip_lora=False)
    changed = [k for k, v in before.items() if after.get(k) != v]
    if changed:
        raise FrozenParameterError(f"backbone weights changed during RL: {', '.join(changed[:5])}")
    planner_dir = None
    if dist.is_main and cfg.save_planner and callable(getattr(planner, "save_pretrained", None)):
        planner_dir = out / "planner"
        planner.save_pretrained(planner_dir)
    result = RLResult(planner, log.history, cfg.steps, reward_count / max(reward_time, 1e-9), planner_dir)
    if dist.is_main:
        summary = {"steps": cfg.steps, "reward_samples_per_s": result.reward_samples_per_s,
                   "final_reward_mean": log.history[-1]["reward_mean"] if log.history else None,
                   "planner_dir": str(planner_dir) if planner_dir else None}
        (out / "rl_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return result


def _rollout(planner, dataset, ctx, idx, decoder, reference, reward_fn, cfg: RLConfig, device) -> dict[str, Any]:
    """Sample ``group`` plans per scene, score them, and keep what the loss needs (no gradients)."""
    sel = torch.tensor(idx)
    inputs = (encode_samples(planner, dataset, ctx, idx, device), ctx.history[sel].to(device), ctx.ego[sel].to(device),
              ctx.command[sel].to(device))
    with torch.no_grad():
        poses, actions = decoder.rl_sample(*inputs, group=cfg.group, **cfg.sample)
        old_logp = decoder.rl_log_prob(*inputs, actions, **cfg.log_prob)
        t0 = time.perf_counter()
        rewards = np.asarray(reward_fn([i for i in idx for _ in range(cfg.group)], poses.detach().cpu().numpy()),
                             dtype=np.float64)
        reward_s = time.perf_counter() - t0
        if rewards.shape != (len(idx) * cfg.group,):
            raise ValidationError(f"RL: reward_fn returned shape {rewards.shape}, expected ({len(idx) * cfg.group},)")
        rewards = torch.from_numpy(np.nan_to_num(rewards, nan=0.0)).float().to(device)  # an unscorable plan earns 0
        adv = group_advantages(rewards, cfg.group, cfg.adv_eps)
        k = old_logp.shape[1]
        if cfg.step_gamma is not None and callable(getattr(decoder, "rl_step_weights", None)):
            w = decoder.rl_step_weights(k, cfg.step_gamma).to(device)
        else:
            w = torch.ones(k, device=device)
        teacher = reference.rl_sample(*inputs, group=1, **cfg.sample)[1] if cfg.bc_weight > 0 else None
        ref_logp = reference.rl_log_prob(*inputs, actions, **cfg.log_prob) if cfg.kl_weight > 0 else None
    return {"inputs": inputs, "actions": actions, "old_logp": old_logp, "adv": adv[:, None] * w[None, :],
            "teacher": teacher, "ref_logp": ref_logp, "rewards": rewards, "reward_s": reward_s}


def _loss(decoder, rollout: dict[str, Any], cfg: RLConfig) -> tuple[torch.Tensor, dict[str, float]]:
    logp = decoder.rl_log_prob(*rollout["inputs"], rollout["actions"], **cfg.log_prob)
    loss, clip_frac = clipped_pg_loss(logp, rollout["old_logp"], rollout["adv"], cfg.clip)
    parts = {"pg_loss": float(loss.detach()), "clip_frac": float(clip_frac)}
    if rollout["teacher"] is not None:
        bc = -decoder.rl_log_prob(*rollout["inputs"], rollout["teacher"], **cfg.log_prob).mean()
        loss = loss + cfg.bc_weight * bc
        parts["bc_loss"] = float(bc.detach())
    if rollout["ref_logp"] is not None:
        log_ratio = rollout["ref_logp"] - logp
        kl = (log_ratio.exp() - log_ratio - 1).mean()
        loss = loss + cfg.kl_weight * kl
        parts["kl"] = float(kl.detach())
    return loss, parts

