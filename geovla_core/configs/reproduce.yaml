# geovla reproduce: the fixed protocol of the paper's Tables 1-3 and the appendix-C probe on the bundled
# maps. Fixed before any result is looked at; every key can be overridden (geovla reproduce all seeds=[0,1,2,3]).
# Scene sets are drawn once from data_seed and are the same for every training seed; each training seed
# gives its own tiny backbone, its own stage-1 runs and its own stage-2 runs.
output_dir: reproduce_out
data_seed: 0
seeds: [0, 1, 2]
scenes:
  n: 1400
  holdout: [fabriksgatan, USA_Peach-4_8_T-1]
  workers: 2
eval:
  held_out_map_scenes: 200   # scored scenes of the maps held out of training
  same_map_scenes: 300       # new scenes on the training maps (none trained on), all scored
  figures: 4                 # turning / curved scenes in the qualitative figure
  bootstrap_draws: 2000
qa:
  n: 3000                    # per kind: static and dynamic Geo-QA at equal scale (Table 3)
  probe_n: 50                # held-out Geo-QA per kind (from the held-out maps' scenes) for the probe
  probe_max_new_tokens: 48
backbone:
  name: llava
  tokenizer_corpus: 500
  tiny: {image_size: 64, patch_size: 8, vision_hidden: 64, llm_hidden: 96, layers: 2, vocab_size: 768}
pretrain:
  epochs: 4
  device: cpu
  checkpoint_every: 0
  tensorboard: false
  progress: false
  lora: {rank: 16, alpha: 32}
  heads: {dim: 128, hidden: 256, standardize: true}
  loss: {tau: 0.07, learn_tau: true, qa_weight: 1.0}
  data: {batch_size: 16, eval_size: 64}
  optim: {lr: 2.0e-3, warmup_steps: 10, grad_clip: 1.0}
finetune:                    # identical for every row of every table
  epochs: 30
  batch_size: 32
  device: cpu
  log_every: 20
  progress: false
  optim: {lr: 2.0e-3, weight_decay: 1.0e-4, betas: [0.9, 0.95], warmup_steps: 20, grad_clip: 1.0}
  cache: {enabled: true}
planners:
  recogdrive: {d_model: 64, num_layers: 4, num_heads: 4, noise_repeats: 4, initial_noise_scale: 0.0}
  dynvla: {d_model: 64, num_layers: 2, num_heads: 4, dct_scale: 2.0, max_coefficient: 96, vocab_size: 256}
tables:
  table1: {planners: [recogdrive, dynvla]}
  table2: {planners: [recogdrive, dynvla], variants: [hdmap, lanes]}
  table3: {planners: [dynvla]}
  probe: {backbones: [baseline, dynamic, static]}
variants:                    # Table 2's decoder-side alternatives (geovla_core.variants)
  hdmap: {radius: 40.0, max_polylines: 24, points: 10, dim: 64}
  lanes: {points: 8, dim: 64, loss_weight: 1.0}
