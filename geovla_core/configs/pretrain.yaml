# Stage 1 (geometry-aware pretraining) at the paper's scale: only what differs from Stage1Config's defaults
# (geovla_core/recipe/config.py, the single source of defaults; rank-16 LoRA in the vision encoder and LLM).
# Run: geovla pretrain pretrain backbone.config.pretrained=/models/llava data.path=geoqa/
epochs: 3
eval_every: 100
checkpoint_every: 200
heads:
  dim: 256                # d_z: a wider shared space for a full-size VLM's pooled features
optim:
  warmup_steps: 50        # ~5 % of a few thousand steps
data:
  batch_size: 32          # global: split over the torchrun processes (more in-batch negatives)
  eval_size: 256
