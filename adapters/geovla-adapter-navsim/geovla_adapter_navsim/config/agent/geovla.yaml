# NAVSIM v1.1 agent config: selects the geovla agent with `agent=geovla` when this package's config folder
# is on Hydra's search path (pkg://geovla_adapter_navsim.config; see the adapter README).
_target_: geovla_adapter_navsim.agent.GeovlaAgent
_convert_: 'all'

planner_path: ???      # a folder saved by planner.save_pretrained / geovla finetune
planner_name: null     # the registered planner (default: the name recorded in the folder)
camera_frames: null    # history frames whose CAM_F0 image is loaded (null: those the planner reads; 3 = current)
device: cpu

trajectory_sampling:
  _target_: nuplan.planning.simulation.trajectory.trajectory_sampling.TrajectorySampling
  _convert_: 'all'
  time_horizon: 4
  interval_length: 0.5
