# Stage 2 (planning fine-tuning), and optionally stage 1 before it (Geo-VLA): paper section 3.5, appendix D.
# Baseline: geovla finetune geovla_core/configs/finetune.yaml data.scenes=runs/scenes planner.config.backbone_path=/models/internvl
# Geo-VLA:  ... geo=true data.qa=runs/geoqa
output_dir: runs/finetune
geo: false                 # true: stage 1 on data.qa first (geovla_core.apply), then stage 2
planner:
  name: recogdrive         # any registered planner (geovla plugins): recogdrive, dynvla, ...
  config:                  # the planner factory's config
    backbone: llava        # a registered backbone family, or a saved backbone / Phi* directory
    backbone_path: null    # local weights of that family
    preset: original       # the published decoder sizes
data:
  scenes: null             # scene dataset directory (geovla scenes build)
  split: train             # scenes of this split only (null: all)
  qa: null                 # Geo-QA directory, for geo=true
finetune:                  # ReCogDrive's planner protocol
  seed: 0
  epochs: 10
  max_steps: null
  batch_size: 32
  encode_batch_size: 32
  device: auto
  amp: true
  log_every: 10
  progress: true
  verify_frozen: true
  save_planner: true
  optim:
    lr: 1.0e-4
    weight_decay: 1.0e-4
    betas: [0.9, 0.95]
    warmup_steps: 500
    min_lr_ratio: 0.0
    grad_clip: 1.0
  cache:
    enabled: true          # Phi* is frozen: compute its hidden states once (fp16, memory-mapped)
    dir: null              # default: <output>/feature_cache (or <output>/stage2/feature_cache)
    reuse: true
pretrain: {}               # stage-1 config for geo=true (see pretrain.yaml); its backbone section is ignored
