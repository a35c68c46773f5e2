"""Stage 1: geometry-aware pretraining of any backbone on Geo-QA (paper section 3.4, appendix D).

    result = pretrain(backbone, dataset, config, "runs/stage1")
    phi_star = result.backbone        # same class as ``backbone``, LoRA merged, heads discarded

Only LoRA (in the vision encoder and the LLM) and the projection heads g_v, g_t train, with
``L_pre = L_con + lambda * L_qa``; everything else, and any module passed as ``frozen`` (e.g. the
planner's action decoder), is checked to be bitwise unchanged at the end. The same call runs
single-process or under ``torchrun`` (DDP, or FSDP with ``distributed.strategy=fsdp``).
"""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import torch
from torch import nn

from ..seeding import isolated_rng
from ..errors import ValidationError
from . import distributed as D
from . import fsdp as F
from .checkpoint import CheckpointError, changed_keys, latest_checkpoint, rng_state, save_checkpoint, set_rng_state
from .config import Stage1Config, load_config
from .data import BatchPlan, collate, image_groups, split_indices
from .heads import ContrastiveHeads
from .lora import apply_lora, assert_unchanged, check_trainable, fingerprint
from .losses import in_batch_accuracy, info_nce, l2_normalize, pretrain_loss, retrieval_accuracy, similarity_logits
from .optim import autocast, build_optimizer, build_scheduler, clip_gradients
from .progress import progress_bar
from .runlog import RunLog

Callback = Callable[[int, dict[str, Any]], None]


@dataclass
class Stage1Result:
    backbone: nn.Module  # Phi*: LoRA merged into the weights, heads discarded
    history: list[dict[str, Any]]  # one record per optimiser step (and "eval" records)
    eval_before: dict[str, float] = field(default_factory=dict)
    eval_after: dict[str, float] = field(default_factory=dict)
    adapter_dir: Path | None = None  # peft adapter (save_pretrained of the PeftModel)
    merged_dir: Path | None = None  # the merged Phi* (backbone.save_pretrained)
    steps: int = 0
    trainable_parameters: int = 0


class Stage1Model(nn.Module):
    """Backbone (with LoRA) + heads; ``forward`` computes the stage-1 losses so DDP/FSDP can wrap it."""

    def __init__(self, backbone: nn.Module, heads: ContrastiveHeads, qa_weight: float, world_size: int):
        super().__init__()
        self.backbone = backbone
        self.heads = heads
        self.qa_weight = qa_weight
        self.world_size = world_size

    def embed(self, images: torch.Tensor, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        z_i = l2_normalize(self.heads.g_v(self.backbone.pool_vision(images)))
        z_t = l2_normalize(self.heads.g_t(self.backbone.pool_text(texts)))
        return z_i, z_t

    def qa_terms(self, images, questions, answers) -> tuple[torch.Tensor, torch.Tensor]:
        """(sum of answer-token NLL, answer-token count) on this rank."""
        if hasattr(self.backbone, "qa_loss_terms"):
            return self.backbone.qa_loss_terms(images, questions, answers)
        # a backbone with only the mean: weight it as if every sample had one answer token
        return self.backbone.qa_loss(images, questions, answers) * len(answers), torch.tensor(float(len(answers)))

    def forward(self, images, questions, answers, texts, mode: str = "train"):
        """``mode``: "train" (L_con + lambda L_qa), "contrastive" (L_con only: a step without the QA term),
        "embed" (the projections) or "qa" (the QA loss terms)."""
        if mode == "embed":
            return self.embed(images, texts)
        if mode == "qa":
            return self.qa_terms(images, questions, answers)
        z_i, z_t = self.embed(images, texts)
        # in-batch negatives over the global batch: gather every rank's projections (with gradients)
        logits = similarity_logits(D.gather_with_grad(z_i), D.gather_with_grad(z_t), self.heads.logit_scale())
        l_con, l_i2t, l_t2i = info_nce(logits)
        out = {"l_con": l_con.detach(), "l_i2t": l_i2t.detach(), "l_t2i": l_t2i.detach()}
        if self.qa_weight > 0 and mode == "train":
            total, count = self.qa_terms(images, questions, answers)
            n_global = D.all_reduce_sum(count.float().to(total.device)).clamp_min(1.0)
            # normalised by the global answer-token count; x world because DDP averages gradients over ranks
            l_qa = total / n_global * self.world_size
            out["l_qa"] = D.all_reduce_sum(total.detach()) / n_global
        else:
            l_qa = torch.zeros((), device=l_con.device)
            if mode == "train":  # a contrastive-only step of loss.qa_every > 1 logs no QA loss
                out["l_qa"] = l_qa
        out["loss"] = pretrain_loss(l_con, l_qa, self.qa_weight)
        out["acc_i2t"], out["acc_t2i"] = in_batch_accuracy(logits.detach())
        return out


def pretrain(backbone: nn.Module, dataset: Sequence[dict[str, Any]], config: Any = None,
             output_dir: str | Path = "runs/stage1", *, eval_dataset: Sequence[dict[str, Any]] | None = None,
             frozen: Sequence[nn.Module] = (), resume: bool = False,
             callbacks: Sequence[Callback] = ()) -> Stage1Result:
    """Run stage 1 and return the merged Phi*.

    Arguments:
        backbone: an ``nn.Module`` satisfying :class:`geovla_core.planner.Backbone`.
        dataset: Geo-QA samples (dicts with image/question/answer/text/category).
        config: a :class:`Stage1Config`, dict or YAML path (see ``geovla_core/configs/pretrain.yaml``).
        output_dir: receives ``metrics.jsonl``, ``checkpoints/``, ``adapter/`` and ``merged/``.
        eval_dataset: held-out samples for retrieval accuracy; default: ``data.eval_size`` samples of ``dataset``.
        frozen: other modules (an action decoder...) that must stay untouched; checked at the end.
        resume: continue from the newest checkpoint in ``output_dir/checkpoints`` (fresh start if none).
        callbacks: ``callback(step, record)`` after every optimiser step.
    """
    cfg = config.validate() if isinstance(config, Stage1Config) else load_config(config)
    info = D.init_distributed(cfg.device, cfg.distributed.backend)
    try:
        # its own seeded generators: the result never depends on what the process drew before
        with isolated_rng(cfg.seed):
            return _Run(cfg, info, backbone, dataset, eval_dataset, Path(output_dir), frozen, callbacks).run(resume)
    finally:
        D.shutdown(info)


class _Run:
    def __init__(self, cfg: Stage1Config, info: D.DistInfo, backbone, dataset, eval_dataset, out: Path, frozen,
                 callbacks):
        self.cfg, self.info, self.out = cfg, info, out
        self.dataset, self.callbacks = dataset, list(callbacks)
        if len(dataset) == 0:
            raise ValidationError("stage 1 got an empty dataset")
        by_image = cfg.data.split == "image" and eval_dataset is None
        groups = image_groups(dataset) if by_image or cfg.data.unique_images else None
        if eval_dataset is not None:
            self.train_idx, self.eval_data, self.eval_idx = list(range(len(dataset))), eval_dataset, list(range(len(eval_dataset)))
        else:
            self.train_idx, self.eval_idx = split_indices(len(dataset), cfg.data.eval_size, cfg.seed,
                                                          groups if by_image else None)
            self.eval_data = dataset
        torch.manual_seed(cfg.seed)  # LoRA and head initialisation: identical on every rank
        self.frozen = list(frozen)
        for m in self.frozen:
            m.requires_grad_(False)
        self.frozen_fp = [fingerprint(m, skip_lora=False) for m in self.frozen]
        backbone.to(info.device)
        backbone.requires_grad_(False)
        self.base_fp = fingerprint(backbone)
        self.peft = apply_lora(backbone, cfg.lora)
        heads = ContrastiveHeads(backbone.vision_feature_dim, backbone.text_feature_dim, cfg.heads, cfg.loss)
        self.model = Stage1Model(backbone, heads.to(info.device), cfg.loss.qa_weight, info.world_size)
        self.n_trainable = check_trainable(self.model.named_parameters(), ("heads.",))
        if cfg.heads.standardize:
            self._standardize_heads()
        self.sharded = info.enabled and cfg.distributed.strategy == "fsdp"
        self.skeleton = F.meta_skeleton(self.peft) if self.sharded else None  # to rebuild Phi* unsharded
        self.wrapped = D.wrap(self.model, info, cfg.distributed.strategy, cfg.distributed.fsdp_layers)
        if self.sharded:  # parameters are now DTensors: check each rank's own shards at the end
            self.base_fp = fingerprint(self.model.backbone)
        self.named = [(n, p) for n, p in self.model.named_parameters() if p.requires_grad]
        self.plan = BatchPlan(self.train_idx, cfg.data.batch_size, info.world_size, info.rank, cfg.seed,
                              groups if cfg.data.unique_images else None)
        per_epoch = self.plan.per_epoch // cfg.optim.grad_accum
        if per_epoch == 0 and cfg.max_steps is None:
            raise ValidationError(f"an epoch has {self.plan.per_epoch} micro-batches, fewer than "
                                  f"optim.grad_accum={cfg.optim.grad_accum}")
        self.total = cfg.max_steps or cfg.epochs * per_epoch
        group_lr = dict(cfg.optim.lr_by_prefix or {})
        if cfg.optim.head_lr is not None:
            group_lr["heads."] = cfg.optim.head_lr
        self.optimizer = build_optimizer(self.named, cfg.optim, group_lr)
        self.scheduler = build_scheduler(self.optimizer, cfg.optim, self.total)

    @torch.no_grad()
    def _standardize_heads(self) -> None:
        """Set the heads' input :class:`Standardize` to the pooled features' mean/std over a seeded subset of
        training samples, before any update (LoRA starts as the identity, so a resumed run gets the same)."""
        cfg, info = self.cfg, self.info
        n = min(cfg.heads.stats_samples, len(self.train_idx))
        order = torch.randperm(len(self.train_idx), generator=torch.Generator().manual_seed(cfg.seed + 104729))
        mine = [self.train_idx[k] for k in order[:n].tolist()][info.rank::info.world_size]
        self.model.eval()
        dims = {"v": self.model.backbone.vision_feature_dim, "t": self.model.backbone.text_feature_dim}
        acc = {key: [torch.zeros(d, dtype=torch.float64, device=info.device)] * 2 for key, d in dims.items()}
        for k in range(0, len(mine), max(1, self.cfg.data.batch_size)):
            b = collate([self.dataset[i] for i in mine[k:k + self.cfg.data.batch_size]])
            with autocast(info.device, cfg.amp):
                feats = {"v": self.model.backbone.pool_vision(b["images"].to(info.device)),
                         "t": self.model.backbone.pool_text(b["texts"])}
            for key, h in feats.items():
                h = h.double()
                acc[key] = [acc[key][0] + h.sum(0), acc[key][1] + (h * h).sum(0)]
        for key, head in (("v", self.model.heads.g_v), ("t", self.model.heads.g_t)):
            total, squares = (D.all_reduce_sum(x) for x in acc[key])
            mean = total / n
            std = (squares / n - mean * mean).clamp_min(0).sqrt()
            head[0].set_stats(mean.float(), std.float())
        self.model.train()

    # ----------------------------------------------------------------- checkpoints
    def _trainable_state(self) -> dict[str, torch.Tensor]:
        """Full tensors (gathered on every rank under FSDP: call it on all ranks)."""
        return {n: F.full(p.detach()) for n, p in self.named}

    def _save(self, step: int, eval_before: dict) -> None:
        params = self._trainable_state()
        optimizer = F.FullStateOptimizer(self.optimizer) if self.sharded else self.optimizer
        states = D.all_gather_object(rng_state())
        if self.info.is_main:
            save_checkpoint(self.out / "checkpoints", step, params, optimizer, self.scheduler,
                            states, {"eval_before": eval_before, "world_size": self.info.world_size,
                                     "micro_batches": step * self.cfg.optim.grad_accum,
                                     "config": self.cfg.to_dict()}, keep=self.cfg.keep_checkpoints)
        D.barrier()

    def _restore(self) -> tuple[int, dict]:
        ck = latest_checkpoint(self.out / "checkpoints")
        if ck is None:
            return 0, {}
        changed = changed_keys(ck.meta.get("config") or {}, self.cfg.to_dict())
        if changed:
            raise CheckpointError(f"{ck.path}: was written with another config ({', '.join(changed[:8])}"
                                  f"{' ...' if len(changed) > 8 else ''} changed); resume with the same config, "
                                  f"or start a new run in another output folder")
        if ck.meta.get("world_size") != self.info.world_size:
            raise CheckpointError(f"{ck.path}: written by {ck.meta.get('world_size')} processes, resuming with "
                                  f"{self.info.world_size}; resume with the same number of processes")
        names = {n for n, _ in self.named}
        if set(ck.params) != names:
            raise CheckpointError(f"{ck.path}: its trainable parameters do not match this model's "
                                  f"({len(ck.params)} vs {len(names)}); was the config changed?")
        for n, p in self.named:
            F.copy_full_(p, ck.params[n])
        if self.sharded:
            F.load_full_optimizer_state(self.optimizer, ck.optimizer)
        else:
            self.optimizer.load_state_dict(ck.optimizer)
        self.scheduler.load_state_dict(ck.scheduler)
        set_rng_state(ck.rng[self.info.rank])
        return ck.step, ck.meta.get("eval_before", {})

    # ----------------------------------------------------------------- evaluation
    @torch.no_grad()
    def evaluate(self) -> dict[str, float]:
        """Held-out image-to-text retrieval over the whole held-out set (and within each sample's category),
        and the held-out QA loss."""
        if len(self.eval_idx) < 2:
            return {}
        self.model.eval()
        w, r = self.info.world_size, self.info.rank
        idx = self.eval_idx + self.eval_idx[: (-len(self.eval_idx)) % w]  # pad to a multiple of the world
        mine = idx[r::w]
        z_i, z_t, nll, count = [], [], torch.zeros((), device=self.info.device), torch.zeros((), device=self.info.device)
        step = max(1, self.plan.local)
        for k in range(0, len(mine), step):
            b = collate([self.eval_data[i] for i in mine[k:k + step]])
            images = b["images"].to(self.info.device)
            with autocast(self.info.device, self.cfg.amp):
                zi, zt = self.wrapped(images, b["questions"], b["answers"], b["texts"], mode="embed")
                s, c = self.wrapped(images, b["questions"], b["answers"], b["texts"], mode="qa")
            z_i.append(zi.float()), z_t.append(zt.float())
            nll, count = nll + s.float(), count + c.float().to(nll.device)
        zi_all, zt_all = D.gather_with_grad(torch.cat(z_i)), D.gather_with_grad(torch.cat(z_t))
        n_local = len(mine)  # gathered position p holds rank p // n_local's sample p % n_local
        gathered = [idx[(p % n_local) * w + p // n_local] for p in range(len(idx))]
        keep = _first_occurrence(gathered, len(self.eval_idx))
        texts = [str(self.eval_data[gathered[k]]["text"]) for k in keep]
        groups = [str(self.eval_data[gathered[k]].get("category", "")) for k in keep]
        logits = zi_all[keep] @ zt_all[keep].t()
        metrics = retrieval_accuracy(logits, texts, groups)
        metrics["qa_loss"] = float(D.all_reduce_sum(nll) / D.all_reduce_sum(count).clamp_min(1))
        self.model.train()
        return metrics

    # ----------------------------------------------------------------- training
    def run(self, resume: bool) -> Stage1Result:
        cfg, info = self.cfg, self.info
        start, eval_before = self._restore() if resume else (0, {})
        if start == 0:
            torch.manual_seed(cfg.seed + 1 + info.rank)  # LoRA dropout: a different stream per rank
        log = RunLog(self.out / "metrics.jsonl", info.is_main, cfg.tensorboard, resume_step=start if resume else None)
        if not eval_before:
            eval_before = self.evaluate()
            log.log({"step": 0, "kind": "eval", **eval_before})
        self.model.train()
        bar = progress_bar(info.is_main and cfg.progress, self.total, "stage 1", initial=start)
        accum = cfg.optim.grad_accum
        for step in range(start, self.total):
            t0, sums, samples, epoch = time.perf_counter(), {}, 0, 0
            mode = "train" if step >= cfg.loss.contrastive_warmup and \
                (step - cfg.loss.contrastive_warmup) % cfg.loss.qa_every == 0 else "contrastive"
            for a in range(accum):
                epoch, indices = self.plan.batch(step * accum + a)
                b = collate([self.dataset[i] for i in indices])
                sync = contextlib.nullcontext() if a == accum - 1 or not hasattr(self.wrapped, "no_sync") \
                    else self.wrapped.no_sync()
                with sync:
                    with autocast(info.device, cfg.amp):
                        out = self.wrapped(b["images"].to(info.device), b["questions"], b["answers"], b["texts"],
                                           mode=mode)
                    (out["loss"] / accum).backward()
                for k, v in out.items():
                    sums[k] = sums.get(k, 0.0) + float(v.detach() if torch.is_tensor(v) else v) / accum
                samples += len(indices) * info.world_size
            grad_norm = clip_gradients([p for _, p in self.named], cfg.optim.grad_clip)
            lr = self.scheduler.get_last_lr()[0]
            self.optimizer.step()
            self.scheduler.step()
            self.optimizer.zero_grad(set_to_none=True)
            record = {"step": step + 1, "epoch": epoch, **sums, "lr": lr, "grad_norm": grad_norm,
                      "tau": self.model.heads.tau(),
                      "samples_per_s": samples / max(time.perf_counter() - t0, 1e-9)}
            if cfg.eval_every and (step + 1) % cfg.eval_every == 0 and step + 1 < self.total:
                record["eval"] = self.evaluate()
            if (step + 1) % cfg.log_every == 0 or step + 1 == self.total:
                log.log(record)
            for cb in self.callbacks:
                cb(step + 1, record)
            if cfg.checkpoint_every and (step + 1) % cfg.checkpoint_every == 0 and step + 1 < self.total:
                self._save(step + 1, eval_before)
            bar.update(1)
            bar.set_postfix(loss=f"{sums['loss']:.3f}", con=f"{sums['l_con']:.3f}",
                            **({"qa": f"{sums['l_qa']:.3f}"} if "l_qa" in sums else {}))
        bar.close()
        eval_after = self.evaluate()
        log.log({"step": self.total, "kind": "eval", **eval_after})
        log.close()
        return self._finish(log.history, eval_before, eval_after)

    def _finish(self, history, eval_before, eval_after) -> Stage1Result:
        for m, before in zip(self.frozen, self.frozen_fp):
            assert_unchanged(before, fingerprint(m, skip_lora=False), f"frozen module {type(m).__name__}")
        if self.sharded:
            F.reshard_all(self.model)
        assert_unchanged(self.base_fp, fingerprint(self.model.backbone), "a non-LoRA backbone weight")
        peft = self._unsharded_peft() if self.sharded else self.peft
        adapter_dir = merged_dir = None
        if self.info.is_main and self.cfg.save_adapter:
            adapter_dir = self.out / "adapter"
            peft.save_pretrained(str(adapter_dir))
        merged = peft.merge_and_unload()
        if self.info.is_main and self.cfg.save_merged:
            merged_dir = self.out / "merged"
            save_backbone(merged, merged_dir)
        if self.info.is_main:
            summary = {"steps": self.total, "trainable_parameters": self.n_trainable, "eval_before": eval_before,
                       "eval_after": eval_after, "adapter_dir": str(adapter_dir) if adapter_dir else None,
                       "merged_dir": str(merged_dir) if merged_dir else None}
            (self.out / "stage1_summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        D.barrier()
        return Stage1Result(merged, history, eval_before, eval_after, adapter_dir, merged_dir, self.total,
                            self.n_trainable)


    def _unsharded_peft(self):
        """FSDP: the trained weights gathered into the meta copy of the LoRA model taken before sharding."""
        state = F.full_model_state(self.model)
        prefix = "backbone."
        weights = {"base_model.model." + k[len(prefix):]: v.to(self.info.device)
                   for k, v in state.items() if k.startswith(prefix)}
        self.skeleton.load_state_dict(weights, strict=True, assign=True)
        return self.skeleton


def save_backbone(backbone: nn.Module, directory: Path) -> None:
    """``backbone.save_pretrained`` when it has one, else its state dict as ``model.safetensors``."""
    if callable(getattr(backbone, "save_pretrained", None)):
        backbone.save_pretrained(directory)
        return
    from safetensors.torch import save_file

    directory.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().cpu().contiguous() for k, v in backbone.state_dict().items()},
              str(directory / "model.safetensors"))


def _first_occurrence(gathered: list[int], n: int) -> list[int]:
    """Indices into the gathered arrays that keep each held-out sample once (drops the world padding)."""
    seen, keep = set(), []
    for pos, idx in enumerate(gathered):
        if idx not in seen:
            seen.add(idx)
            keep.append(pos)
    return keep[:n]

