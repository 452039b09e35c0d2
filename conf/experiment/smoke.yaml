# @package _global_
# End to end in under 2 minutes on 2 cores: collect, train, evaluate, checkpoint.
#   python -m cpp_rl.train experiment=smoke hydra.run.dir=/tmp/smoke
defaults:
  - override /model: cpu16
  - override /algo: sac_cpu

env:
  num_envs: 8
  max_steps: 100
algo:
  batch_size: 64
  buffer_size: 10000
  total_frames: 2048
  init_random_frames: 512
  frames_per_batch: 64
  utd_ratio: 0.25
train:
  eval_every_frames: 1024
  eval_episodes: 2
  eval_max_steps: 100
  checkpoint_every_min: 1.0
