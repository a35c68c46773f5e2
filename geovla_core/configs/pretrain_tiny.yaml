# Stage 1 on the quickstart's tiny random LLaVA-style backbone, CPU-sized (~3 min on one thread); only what
# differs from Stage1Config's defaults. Used by examples/pretrain_tiny.py; the quickstart's pretrain section
# holds the same settings (docs/experiments/2026-12-14-stage1-tiny-retrieval.md).
epochs: 6
device: cpu
log_every: 4
eval_every: 116
checkpoint_every: 0
tensorboard: false
backbone:
  config:
    tiny: {seed: 0, vision: clip, llm: llama, image_size: 64, patch_size: 8, vision_hidden: 64, llm_hidden: 96,
           layers: 2, vocab_size: 768}
heads: {hidden: 256, standardize: true}   # standardize: the random tower pools every image alike
loss: {learn_tau: true}
optim: {lr: 2.0e-3}
