# geovla quickstart: the README's main job, sized for 2 CPU cores (about 10-15 minutes).
# Every key can be overridden on the command line: geovla quickstart scenes.n=800 seed=1
seed: 0
output_dir: quickstart_out
device: cpu
scenes:
  n: 1400                  # training + held-out scenes, logged CommonRoad traffic first
  # maps kept out of training entirely: their scenes are the evaluation set
  holdout: [fabriksgatan, USA_Peach-4_8_T-1]
  workers: 2
  include_logged: true     # false: generated scenes only (a tiny run then still reaches every map)
eval:
  max_scenes: 200          # held-out maps' scenes scored (all of them if fewer)
  # a second held-out set, all of it scored: new generated scenes on the TRAINING maps (seed + 1, none
  # trained on), as in NAVSIM, whose navtest shares navtrain's cities; 0 scores the held-out maps only
  same_map_scenes: 300
  figures: 4               # bird's-eye figures of turning scenes per planner
  # true: each planner scored once more on the held-out maps with every camera image replaced by uniform
  # gray ("(blank image)" rows): whether its plans depend on the camera (a uniform image is out of
  # distribution, so not what vision is worth); ~15 s per planner
  blank_image_rows: false
qa:
  n: 1000                  # balanced Geo-QA samples (200 per category)
  kind: static
backbone:                  # a tiny random LLaVA-style backbone (geovla-adapter-hf), shared by both planners
  name: llava
  tokenizer_corpus: 500     # static + dynamic Geo-QA texts per kind for the tokenizer, drawn apart from qa.n
  tiny: {seed: 0, image_size: 64, patch_size: 8, vision_hidden: 64, llm_hidden: 96, layers: 2, vocab_size: 768}
pretrain:                  # stage 1 (Geo-VLA only); ~3 min on 1 CPU thread
  epochs: 6                # still improving at 3 (docs/experiments/2026-12-15-quickstart-settings.md)
  device: cpu
  checkpoint_every: 0
  tensorboard: false
  lora: {rank: 16, alpha: 32}
  heads: {dim: 128, hidden: 256, standardize: true}  # standardize: the random tower pools all images alike
  loss: {tau: 0.07, learn_tau: true, qa_weight: 1.0}
  data: {batch_size: 16, eval_size: 64}
  optim: {lr: 2.0e-3, warmup_steps: 10, grad_clip: 1.0}
finetune:                  # stage 2, identical for baseline and Geo-VLA
  epochs: 30               # at 12 both decoders underfit (docs/experiments/2026-12-15-quickstart-settings.md)
  batch_size: 32
  device: cpu
  log_every: 20
  optim: {lr: 2.0e-3, weight_decay: 1.0e-4, betas: [0.9, 0.95], warmup_steps: 20, grad_clip: 1.0}
  cache: {enabled: true}
planners:                  # registered planner name -> factory config (decoder sizes)
  # noise_repeats 4: 4x the noise levels per feature for ~1.3x the step cost; initial_noise_scale 0: DDIM
  # from the prior mean, not one arbitrary draw (measured: docs/experiments/2026-12-15-quickstart-settings.md)
  recogdrive: {d_model: 64, num_layers: 4, num_heads: 4, noise_repeats: 4, initial_noise_scale: 0.0}
  # FAST sized for ~1k trajectories: no clipping up to 34 m/s (docs/experiments/2026-12-15-quickstart-settings.md)
  dynvla: {d_model: 64, num_layers: 2, num_heads: 4, dct_scale: 2.0, max_coefficient: 96, vocab_size: 256, normalization: units}
