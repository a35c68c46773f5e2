# Stage 1 on a tiny random LLaVA-style backbone, CPU-sized (minutes). Used by examples/pretrain_tiny.py.
seed: 0
epochs: 1
max_steps: 240
device: cpu
log_every: 10
eval_every: 80
checkpoint_every: 80
backbone:
  name: llava
  config:
    tiny: {seed: 0, vision: clip, llm: llama, image_size: 96}
lora: {rank: 16, alpha: 32, dropout: 0.0}
heads: {dim: 64, hidden: 0}
loss: {tau: 0.07, qa_weight: 1.0}
optim: {lr: 5.0e-4, warmup_steps: 20, grad_clip: 1.0}
data: {batch_size: 16, eval_size: 96}
