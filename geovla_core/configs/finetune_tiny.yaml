# CPU-sized stage 2 on a tiny backbone (minutes on 2 cores): the quickstart's and the tests' scale.
output_dir: runs/finetune_tiny
geo: false
planner:
  name: recogdrive
  config:
    backbone: llava        # or a Phi* directory written by geovla pretrain (<output>/merged)
    backbone_config:
      tiny: {seed: 0}      # a tiny random LLaVA-style backbone (geovla-adapter-hf)
    d_model: 64
    num_layers: 4
    num_heads: 4
data:
  scenes: null
  split: train
  qa: null
finetune:
  seed: 0
  epochs: 30
  batch_size: 16
  device: cpu
  log_every: 5
  optim:
    lr: 2.0e-3
    weight_decay: 1.0e-4
    betas: [0.9, 0.95]
    warmup_steps: 10
    grad_clip: 1.0
  cache:
    enabled: true
pretrain:
  max_steps: 60
  device: cpu
  checkpoint_every: 0
  tensorboard: false
  lora: {rank: 8, alpha: 16}
  data: {batch_size: 16, eval_size: 32}
