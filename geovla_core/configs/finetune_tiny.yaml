# CPU-sized stage 2 on a tiny backbone (minutes on 2 cores): the quickstart's and the tests' scale; only what
# differs from the FinetuneJob schema's defaults (geovla_core/recipe/jobs.py).
output_dir: runs/finetune_tiny
planner:
  name: recogdrive
  config:
    backbone: llava        # or a Phi* directory written by geovla pretrain (<output>/merged)
    backbone_config:
      tiny: {seed: 0}      # a tiny random LLaVA-style backbone (geovla-adapter-hf)
finetune:
  epochs: 30
  device: cpu
  log_every: 5
  optim: {lr: 2.0e-3, warmup_steps: 10}
  cache: {enabled: true}
pretrain:
  max_steps: 60
  device: cpu
  checkpoint_every: 0
  tensorboard: false
  lora: {rank: 8, alpha: 16}
  data: {eval_size: 32}
