"""Stage 2: planning fine-tuning with the backbone frozen (paper section 3.5, appendix D).

    result = finetune(planner, plan_dataset, config, "runs/stage2")

Only ``planner.decoder`` trains, with its own ``decoder.loss`` (the baseline's imitation objective);
the backbone is put in eval mode, excluded from the optimiser, and checked to be unchanged at the end.
With ``checkpoint_every=N`` an atomic safetensors checkpoint (decoder weights, optimiser, scheduler, RNG
states and the batch order) is written every N steps, and ``finetune(..., resume=True)`` continues a
killed run from the newest one to the same final weights as an uninterrupted run.
Because it is frozen, its hidden states can be computed once and read back from an on-disk cache
(``cache.enabled=true``, see :mod:`geovla_core.recipe.feature_cache`) instead of every step.

``plan_dataset`` is any sequence whose items are ``(PlanningInput, Trajectory)`` pairs, objects with
``.input`` and ``.expert`` (a :class:`geovla_core.scenes.SceneDataset` item), or dicts with those keys.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import ValidationError
from ..planner import check_planner, input_frames
from .config import CacheSettings, OptimSettings, Stage2Config, load_stage2_config  # noqa: F401 (re-exported)
from .distributed import pick_device
from .feature_cache import FeatureCache, build_feature_cache, open_if_valid
from ..seeding import isolated_rng
from .checkpoint import latest_checkpoint, restore_decoder_run, rng_state, save_checkpoint
from .lora import FrozenParameterError, fingerprint
from .optim import autocast, build_optimizer, build_scheduler, clip_gradients
from .plan_samples import PlanContext, as_plan_sample, encode_samples, planner_dataset  # noqa: F401 (as_plan_sample re-exported)
from .progress import progress_bar
from .runlog import RunLog

Callback = Callable[[int, dict[str, Any]], None]


@dataclass
class Stage2Result:
    planner: Any
    history: list[dict[str, Any]]
    steps: int
    trainable_parameters: int
    samples_per_s: float  # training throughput (cache build excluded)
    cache_bytes: int | None = None  # size of the feature cache on disk, when used
    cache_build_s: float | None = None
    planner_dir: Path | None = None


def _backbone_key(fp: dict) -> str:
    return hashlib.sha256(json.dumps(sorted(fp.items()), default=str).encode()).hexdigest()


# ------------------------------------------------------------------------ loop
def finetune(planner: Any, dataset: Sequence[Any], config: Any = None, output_dir: str | Path = "runs/stage2",
             *, resume: bool = False, callbacks: Sequence[Callback] = ()) -> Stage2Result:
    """Train ``planner.decoder`` with its own loss on ``dataset``; the backbone stays frozen (asserted).

    ``config``: :class:`Stage2Config`, dict or YAML path (``geovla_core/configs/finetune.yaml``).
    ``resume``: continue from the newest checkpoint in ``output_dir/checkpoints`` (a fresh start if none).
    Writes ``metrics.jsonl``, ``stage2_summary.json``, ``feature_cache/`` (if enabled), ``checkpoints/``
    (with ``checkpoint_every``) and ``planner/``.
    """
    cfg = config.validate() if isinstance(config, Stage2Config) else load_stage2_config(config)
    # its own seeded generators: the result never depends on what the process drew before
    with isolated_rng(cfg.seed):
        return _finetune(planner, dataset, cfg, output_dir, resume, callbacks)


def _finetune(planner: Any, dataset: Sequence[Any], cfg: Stage2Config, output_dir: str | Path, resume: bool,
              callbacks: Sequence[Callback]) -> Stage2Result:
    check_planner(planner)
    dataset = planner_dataset(dataset, planner)  # with the earlier frames of a planner that reads them
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    backbone, decoder = planner.backbone, planner.decoder
    device = pick_device(cfg.device, 0)
    backbone.to(device).eval().requires_grad_(False)
    decoder.to(device).train()
    backbone_ids = {id(p) for p in backbone.parameters()}
    shared = [n for n, p in decoder.named_parameters() if id(p) in backbone_ids]
    if shared:
        raise FrozenParameterError(f"the decoder shares parameters with the frozen backbone: {', '.join(shared[:3])}")
    decoder.requires_grad_(True)
    named = list(decoder.named_parameters())
    n_trainable = sum(p.numel() for _, p in named)
    if n_trainable == 0:
        raise ValidationError(f"decoder {type(decoder).__name__} has no parameters to train")
    before = fingerprint(backbone, skip_lora=False)

    prompt = getattr(planner, "prompts", None)
    prompt_one = (lambda x: prompt([x])[0]) if callable(prompt) else \
        (lambda x: planner.prompt_builder(x.history, x.ego_state, x.command))
    ctx = PlanContext(dataset, prompt_one, int(decoder.num_poses))
    n = len(ctx)
    fit = getattr(decoder, "fit_to_targets", None)  # optional: data-dependent preprocessing (e.g. a FAST tokenizer)
    if callable(fit):
        fit(ctx.target)
    # optional: per-sample extra targets for decoder.loss, e.g. DynVLA's dynamics tokens from the scenes' futures
    fit_data = getattr(decoder, "fit_to_dataset", None)
    extras = (fit_data(dataset) if callable(fit_data) else None) or {}

    cache: FeatureCache | None = None
    cache_build_s = None
    # the cache holds F only; a decoder that runs the backbone's LLM on the prompt (needs_lm_inputs) reads more
    if cfg.cache.enabled and not getattr(decoder, "needs_lm_inputs", False):
        cache_dir = Path(cfg.cache.dir) if cfg.cache.dir else out / "feature_cache"
        frames = input_frames(planner)
        key = f"{_backbone_key(before)}:{ctx.data_key}" + ("" if len(frames) == 1 else f":frames={list(frames)}")
        storage = {"dtype": cfg.cache.dtype, "int8_scales": cfg.cache.int8_scales}
        cache = open_if_valid(cache_dir, key, **storage) if cfg.cache.reuse else None
        if cache is None:
            t0 = time.perf_counter()
            step = cfg.encode_batch_size
            spans = [list(range(i, min(n, i + step))) for i in range(0, n, step)]
            with progress_bar(cfg.progress, n, "stage 2 cache") as bar:
                cache = build_feature_cache(cache_dir, ((s, encode_samples(planner, dataset, ctx, s, device)) for s in spans),
                                            n, int(backbone.hidden_size), key, on_batch=bar.update, **storage)
            cache_build_s = time.perf_counter() - t0

    # a decoder-side option (geovla_core.variants) reads per-sample inputs besides F: computed once here
    side_fn = getattr(decoder, "side_inputs", None)
    side = side_fn([dataset[i] for i in range(n)]) if callable(side_fn) else None

    feature_dtype = next(decoder.parameters()).dtype  # cached features are dequantised into the decoder's dtype
    per_epoch = math.ceil(n / cfg.batch_size)
    total = cfg.max_steps or cfg.epochs * per_epoch
    optimizer = build_optimizer(named, cfg.optim)
    scheduler = build_scheduler(optimizer, cfg.optim, total)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    order: list[int] = []
    start = 0
    ck_dir = out / "checkpoints"
    run_key = {"data": ctx.data_key, "backbone": _backbone_key(before), "total_steps": total,
               "batch_size": cfg.batch_size, "seed": cfg.seed}
    if resume:
        ck = latest_checkpoint(ck_dir)
        if ck is not None:
            start, order = restore_decoder_run(ck, run_key, decoder, optimizer, scheduler, rng, run_name="stage-2")
    log = RunLog(out / "metrics.jsonl", True, False, resume_step=start if resume else None)
    train_time, seen = 0.0, 0
    with progress_bar(cfg.progress, total, "stage 2") as bar:
        bar.update(start)
        for step in range(start, total):
            if len(order) < min(cfg.batch_size, n):
                order += rng.permutation(n).tolist()
            idx, order = order[: cfg.batch_size], order[cfg.batch_size:]
            t0 = time.perf_counter()
            feats = cache.get(idx, device, feature_dtype) if cache is not None else encode_samples(planner, dataset, ctx, idx, device)
            sel = torch.tensor(idx)
            if side is not None:
                feats = dataclasses.replace(feats, side={k: v[sel].to(device) for k, v in side.items()})
            with autocast(device, cfg.amp):
                loss = decoder.loss(feats, ctx.history[sel].to(device), ctx.ego[sel].to(device),
                                    ctx.command[sel].to(device), ctx.target[sel].to(device),
                                    **{k: v[sel.to(v.device)].to(device) for k, v in extras.items()})
            if not torch.isfinite(loss):
                raise ValidationError(f"stage 2: the decoder loss is {loss.item()} at step {step}")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = clip_gradients([p for _, p in named], cfg.optim.grad_clip)
            optimizer.step()
            scheduler.step()
            train_time += time.perf_counter() - t0
            seen += len(idx)
            loss_value = loss.item()
            record = {"step": step + 1, "loss": loss_value, "lr": optimizer.param_groups[0]["lr"],
                      "grad_norm": grad_norm, "samples_per_s": seen / max(train_time, 1e-9)}
            if (step + 1) % cfg.log_every == 0 or step + 1 == total:
                log.log(record)
            if cfg.checkpoint_every and (step + 1) % cfg.checkpoint_every == 0 and step + 1 < total:
                meta = {**run_key, "order": order, "numpy_generator": rng.bit_generator.state}
                save_checkpoint(ck_dir, step + 1, {k: p.detach() for k, p in named}, optimizer, scheduler,
                                [rng_state()], meta, keep=cfg.keep_checkpoints)
            for cb in callbacks:
                cb(step + 1, record)
            bar.update(1)
            bar.set_postfix(loss=f"{loss_value:.4f}")
    log.close()
    decoder.eval()
    if cfg.verify_frozen:
        after = fingerprint(backbone, skip_lora=False)
        changed = [k for k, v in before.items() if after.get(k) != v]
        if changed:
            raise FrozenParameterError(f"backbone weights changed during stage 2: {', '.join(changed[:5])}")
    planner_dir = None
    if cfg.save_planner and callable(getattr(planner, "save_pretrained", None)):
        planner_dir = out / "planner"
        planner.save_pretrained(planner_dir)
    result = Stage2Result(planner, log.history, total, n_trainable, seen / max(train_time, 1e-9),
                          cache.nbytes if cache is not None else None, cache_build_s, planner_dir)
    summary = {"steps": total, "trainable_parameters": n_trainable, "samples_per_s": result.samples_per_s,
               "cache_bytes": result.cache_bytes, "cache_build_s": cache_build_s,
               "planner_dir": str(planner_dir) if planner_dir else None}
    summary["final_loss"] = log.history[-1]["loss"] if log.history else None
    (out / "stage2_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return result

