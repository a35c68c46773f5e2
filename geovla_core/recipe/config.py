"""Stage-1 and stage-2 configuration: the typed schemas (the single source of their defaults; YAML files only override them)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional, Sequence

from ..errors import ConfigError


@dataclass
class LoraSettings:
    """peft LoRA on the backbone's vision-encoder and LLM targets (``Backbone.lora_targets``)."""

    rank: int = 16
    alpha: float = 32.0
    dropout: float = 0.05
    vision: bool = True  # adapt the vision encoder
    llm: bool = True  # adapt the LLM
    targets: Optional[list[str]] = None  # explicit peft target_modules; overrides vision/llm
    extra_targets: list[str] = field(default_factory=list)  # added to the backbone's (e.g. a patch-embedding conv)


@dataclass
class HeadSettings:
    """The auxiliary projection heads g_v, g_t into the shared d_z space (discarded after stage 1)."""

    dim: int = 128  # d_z
    hidden: int = 0  # 0: LayerNorm + Linear; > 0: LayerNorm + Linear-GELU-Linear with this width
    input_norm: bool = True  # LayerNorm on the pooled features first (their scale differs a lot)
    standardize: bool = False  # centre/scale the pooled features by their training statistics at the start
    stats_samples: int = 512  # training samples those statistics are taken over


@dataclass
class LossSettings:
    tau: float = 0.07  # InfoNCE temperature (initial value when learned)
    learn_tau: bool = False
    max_logit_scale: float = 100.0  # clamp of 1/tau when learned (CLIP's choice)
    qa_weight: float = 1.0  # lambda in L_pre = L_con + lambda * L_qa
    # add lambda * L_qa on every k-th optimiser step only (the QA forward is the costly part); with log_every a
    # multiple of qa_every the logged steps are all contrastive-only: log every step to see L_qa
    qa_every: int = 1
    contrastive_warmup: int = 0  # first optimiser steps with L_con alone, before the QA term joins


@dataclass
class OptimSettings:
    lr: float = 5e-4
    weight_decay: float = 0.01
    betas: list[float] = field(default_factory=lambda: [0.9, 0.999])
    eps: float = 1e-8
    warmup_steps: int = 10
    min_lr_ratio: float = 0.0  # cosine decays to lr * min_lr_ratio
    grad_clip: float = 1.0  # max global gradient norm (0 disables)
    grad_accum: int = 1  # micro-batches per optimiser step
    head_lr: Optional[float] = None  # base lr of the heads g_v, g_t and the temperature (None: lr)
    # base lr of the trainable parameters whose name (in the stage-1 model: "backbone.<backbone's name>") starts so
    lr_by_prefix: dict[str, float] = field(default_factory=dict)


@dataclass
class DataSettings:
    path: Optional[str] = None  # Geo-QA directory or JSONL (CLI only; ``pretrain`` takes a dataset object)
    batch_size: int = 16  # global micro-batch: summed over all ranks
    eval_size: int = 64  # held-out samples for retrieval accuracy (taken from the dataset, never trained on)
    num_workers: int = 0
    split: str = "sample"  # held-out split: "sample" (random samples) or "image" (no held-out image is trained on)
    unique_images: bool = False  # no image twice in one global batch (its two answers would be negatives)
    categories: Optional[list[str]] = None  # CLI: keep only these Geo-QA categories


@dataclass
class BackboneSettings:
    """Which backbone the CLI builds: a registry name and the factory's config."""

    name: str = "llava"
    config: dict[str, Any] = field(default_factory=dict)


@dataclass
class DistributedSettings:
    strategy: str = "ddp"  # "ddp" or "fsdp" (FSDP2 fully_shard; used only when WORLD_SIZE > 1)
    fsdp_layers: Optional[list[str]] = None  # FSDP: blocks sharded one by one, by class-name suffix (None: layers)
    backend: str = "auto"  # "auto": nccl on GPU, gloo on CPU


@dataclass
class Stage1Config:
    seed: int = 0
    epochs: int = 1
    max_steps: Optional[int] = None  # stop after this many optimiser steps (overrides epochs)
    device: str = "auto"  # "auto", "cpu", "cuda", "cuda:1"
    amp: bool = True  # bfloat16 autocast, on GPU only
    log_every: int = 1
    eval_every: int = 0  # 0: evaluate only before and after training
    checkpoint_every: int = 50  # 0 disables periodic checkpoints
    keep_checkpoints: int = 2
    save_adapter: bool = True
    save_merged: bool = True
    tensorboard: bool = True  # if the tensorboard package is installed
    progress: bool = True
    lora: LoraSettings = field(default_factory=LoraSettings)
    heads: HeadSettings = field(default_factory=HeadSettings)
    loss: LossSettings = field(default_factory=LossSettings)
    optim: OptimSettings = field(default_factory=OptimSettings)
    data: DataSettings = field(default_factory=DataSettings)
    backbone: BackboneSettings = field(default_factory=BackboneSettings)
    distributed: DistributedSettings = field(default_factory=DistributedSettings)

    def validate(self) -> "Stage1Config":
        checks = [
            (self.lora.rank > 0, "lora.rank must be positive"),
            (0.0 <= self.lora.dropout < 1.0, "lora.dropout must be in [0, 1)"),
            (self.heads.dim > 0, "heads.dim must be positive"),
            (self.loss.tau > 0, "loss.tau must be positive"),
            (self.loss.qa_weight >= 0, "loss.qa_weight must be >= 0"),
            (self.optim.lr > 0, "optim.lr must be positive"),
            (self.optim.head_lr is None or self.optim.head_lr > 0, "optim.head_lr must be positive"),
            (self.loss.qa_every >= 1, "loss.qa_every must be >= 1"),
            (self.loss.contrastive_warmup >= 0, "loss.contrastive_warmup must be >= 0"),
            (self.data.split in ("sample", "image"), "data.split must be 'sample' or 'image'"),
            (self.optim.grad_accum >= 1, "optim.grad_accum must be >= 1"),
            (self.optim.warmup_steps >= 0, "optim.warmup_steps must be >= 0"),
            (self.data.batch_size >= 2, "data.batch_size must be >= 2 (InfoNCE needs in-batch negatives)"),
            (self.data.eval_size >= 0, "data.eval_size must be >= 0"),
            (self.epochs >= 1 or self.max_steps, "epochs must be >= 1"),
            (self.max_steps is None or self.max_steps >= 1, "max_steps must be >= 1"),
            (self.distributed.strategy in ("ddp", "fsdp"), "distributed.strategy must be 'ddp' or 'fsdp'"),
            (self.distributed.backend in ("auto", "nccl", "gloo"), "distributed.backend must be auto, nccl or gloo"),
        ]
        problems = [msg for ok, msg in checks if not ok]
        if problems:
            raise ConfigError("invalid stage-1 config: " + "; ".join(problems))
        return self

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class CacheSettings:
    enabled: bool = False
    dir: str | None = None  # default: <output_dir>/feature_cache
    reuse: bool = True  # reuse a complete cache built for the same backbone weights and data
    dtype: str = "int8"  # storage of F: int8 (absmax, float16 scales) or float16 (2x the bytes)
    int8_scales: str = "channel"  # int8 only: one scale per channel over each encode batch, or per token (+2/d_h bytes)


@dataclass
class Stage2Config:
    seed: int = 0
    epochs: int = 10
    max_steps: int | None = None  # optimiser steps; overrides epochs
    batch_size: int = 16
    encode_batch_size: int = 32  # backbone forward passes when building the cache
    device: str = "auto"
    amp: bool = True  # bfloat16 autocast on GPU only
    log_every: int = 1
    progress: bool = True
    verify_frozen: bool = True
    save_planner: bool = True  # planner.save_pretrained(<output_dir>/planner) when the planner can save
    checkpoint_every: int = 0  # optimiser steps between checkpoints in <output_dir>/checkpoints (0: none)
    keep_checkpoints: int = 2  # newest checkpoints kept on disk
    optim: OptimSettings = field(default_factory=lambda: OptimSettings(
        lr=1e-4, weight_decay=1e-4, betas=[0.9, 0.95], warmup_steps=0, grad_clip=1.0))
    cache: CacheSettings = field(default_factory=CacheSettings)

    def validate(self) -> Stage2Config:
        checks = [(self.epochs >= 1 or self.max_steps, "epochs must be >= 1"),
                  (self.max_steps is None or self.max_steps >= 1, "max_steps must be >= 1"),
                  (self.batch_size >= 1, "batch_size must be >= 1"),
                  (self.encode_batch_size >= 1, "encode_batch_size must be >= 1"),
                  (self.checkpoint_every >= 0, "checkpoint_every must be >= 0"),
                  (self.keep_checkpoints >= 1, "keep_checkpoints must be >= 1"),
                  (self.optim.lr > 0, "optim.lr must be positive"),
                  (self.optim.grad_accum == 1, "optim.grad_accum is not supported in stage 2 (raise batch_size)"),
                  (self.cache.dtype in ("float16", "int8"), "cache.dtype must be 'float16' or 'int8'"),
                  (self.cache.int8_scales in ("token", "channel"), "cache.int8_scales must be 'token' or 'channel'")]
        problems = [msg for ok, msg in checks if not ok]
        if problems:
            raise ConfigError("invalid stage-2 config: " + "; ".join(problems))
        return self


def load_stage2_config(source: str | Path | dict | Stage2Config | None = None,
                       overrides: Sequence[str] = ()) -> Stage2Config:
    """A validated :class:`Stage2Config` from a YAML path, a bundled name, a dict or a config, plus dotlist overrides."""
    from ..config import load_config as load

    return load(Stage2Config, source, overrides=overrides)



def load_config(source: "str | Path | dict | Stage1Config | None" = None,
                overrides: Sequence[str] = ()) -> Stage1Config:
    """A validated :class:`Stage1Config` from a YAML path, a bundled config name, a dict or a config, plus
    ``key=value`` overrides (:func:`geovla_core.config.load_config` with this schema)."""
    from ..config import load_config as load

    return load(Stage1Config, source, overrides=overrides)
