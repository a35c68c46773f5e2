# geovla quickstart: the README's main job, sized for 2 CPU cores (about 10-15 minutes). Its own settings
# (scenes, eval, qa, backbone) are the defaults of QuickstartConfig (geovla_core/quickstart/config.py); this
# file holds only the stage-1, stage-2 and planner settings it changes from their schemas' defaults.
# Override any key on the command line: geovla quickstart scenes.n=800 seed=1 finetune.epochs=12
# Measurements behind these values: docs/experiments/2026-12-15-quickstart-settings.md
pretrain:                  # stage 1 (Geo-VLA rows only); ~3 min on 1 CPU thread
  epochs: 6                # still improving at 3
  device: cpu
  checkpoint_every: 0
  tensorboard: false
  heads: {hidden: 256, standardize: true}  # standardize: the random tower pools every image alike
  loss: {learn_tau: true}
  optim: {lr: 2.0e-3}
finetune:                  # stage 2, identical for baseline and Geo-VLA
  epochs: 30               # at 12 both decoders underfit
  batch_size: 32
  device: cpu
  log_every: 20
  optim: {lr: 2.0e-3, warmup_steps: 20}   # at 1e-3 still underfitting after 12 epochs
  cache: {enabled: true}
planners:                  # registered planner name -> factory config (decoder sizes)
  # noise_repeats 4: 4x the noise levels per feature for ~1.3x the step cost; initial_noise_scale 0: DDIM
  # from the prior mean, not one arbitrary draw
  recogdrive: {d_model: 64, num_layers: 4, num_heads: 4, noise_repeats: 4, initial_noise_scale: 0.0}
  # FAST sized for ~1k trajectories: no clipping up to 34 m/s
  dynvla: {d_model: 64, num_layers: 2, num_heads: 4, dct_scale: 2.0, max_coefficient: 96, vocab_size: 256, normalization: units}
