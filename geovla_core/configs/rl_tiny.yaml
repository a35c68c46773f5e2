# CPU-sized RL stage on a stage-2 planner (geovla finetune's output_dir/planner): PDMS rewards from geovla's scorer.
output_dir: runs/rl_tiny
planner:
  name: recogdrive
  pretrained: runs/finetune_tiny/planner   # the stage-2 planner to improve
data:
  scenes: null             # a scene dataset directory (geovla scenes build); the train split
rl:
  preset: diffgrpo          # ReCogDrive's DiffGRPO; grpo for token decoders (DynVLA's RFT: KL 1e-3)
  steps: 20
  scenes_per_step: 4
  device: cpu
  log_every: 1
  checkpoint_every: 10
  optim:
    lr: 1.0e-4
