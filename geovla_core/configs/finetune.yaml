# Stage 2 (planning fine-tuning), and with geo=true stage 1 before it (Geo-VLA): only what differs from the
# FinetuneJob schema's defaults (geovla_core/recipe/jobs.py: Stage2Config, Stage1Config, the single source).
# Baseline: geovla finetune finetune data.scenes=runs/scenes planner.config.backbone_path=/models/internvl
# Geo-VLA:  ... geo=true data.qa=runs/geoqa
planner:
  name: recogdrive         # any registered planner (geovla plugins)
  config:                  # the planner factory's config
    backbone: llava        # a registered backbone family, or a saved backbone / Phi* directory
    preset: original       # the published decoder sizes
finetune:                  # ReCogDrive's planner protocol
  batch_size: 32
  log_every: 10
  optim: {warmup_steps: 500}
  cache: {enabled: true}   # Phi* is frozen: compute its hidden states once (int8, memory-mapped)
