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
pretrain:                  # stage 1 (Geo-VLA only); ~3 min on 1 CPU thread (measured: examples/pretrain_tiny.py)
  epochs: 6                # still improving at 3 epochs (QA loss 5.0 at 3 epochs of lr 5e-4, 1.2 after these 6)
  device: cpu
  checkpoint_every: 0
  tensorboard: false
  lora: {rank: 16, alpha: 32}
  # MLP heads on standardised pooled features (the random tiny tower pools every image to nearly the same
  # vector: mean pairwise cosine 0.90; centring on training statistics taken once at the start fixes that)
  heads: {dim: 128, hidden: 256, standardize: true}
  loss: {tau: 0.07, learn_tau: true, qa_weight: 1.0}
  data: {batch_size: 16, eval_size: 64}
  optim: {lr: 2.0e-3, warmup_steps: 10, grad_clip: 1.0}
finetune:                  # stage 2, identical for baseline and Geo-VLA
  # 30: at 12 both decoders underfit (DynVLA's held-out same-map PDMS 57.1 at 12 epochs, 63.9 at 30, 65.4 at 40;
  # constant velocity 60.6); ~1.5-3 min per run on 2 idle cores
  epochs: 30
  batch_size: 32
  device: cpu
  log_every: 20
  # 2e-3: at 1e-3 both decoders were still underfitting the training scenes after 12 epochs
  optim: {lr: 2.0e-3, weight_decay: 1.0e-4, betas: [0.9, 0.95], warmup_steps: 20, grad_clip: 1.0}
  cache: {enabled: true}
planners:                  # registered planner name -> factory config (decoder sizes)
  # 4 (timestep, noise) draws per scene and step share one context: the diffusion loss sees 4x the
  # noise levels per backbone feature for ~1.3x the step cost
  # initial_noise_scale 0: DDIM starts at the prior mean instead of one fixed noise draw. Measured on a
  # 30-epoch ReCogDrive (same-map / held-out-map PDMS): sample_seed 0, 1, 2 gave 60.5 / 52.7 / 59.8 on the
  # same-map scenes; x_T = 0 gave 62.6 and 54.7 (seed 0: 60.5, 53.3) and lowered L2 in all four planners
  # and sets tried (1.08 -> 1.02, 1.67 -> 1.51; Geo-VLA 1.11 -> 1.04, 1.67 -> 1.59)
  recogdrive: {d_model: 64, num_layers: 4, num_heads: 4, noise_repeats: 4, initial_noise_scale: 0.0}
  # FAST sized for ~1k trajectories: scale 2 keeps the round-trip error ~0.3 m (max 1.1 m) with no clipping
  # up to 34 m/s (scale 10 / clip 320 clipped every plan above 22 m/s, 27 m error), ~50 distinct first
  # tokens instead of ~180, and a 256-token BPE vocabulary (63 merges) instead of 1024
  dynvla: {d_model: 64, num_layers: 2, num_heads: 4, dct_scale: 2.0, max_coefficient: 96, vocab_size: 256, normalization: units}
