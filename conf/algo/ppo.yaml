# PPO (clipped surrogate, GAE) on the same SGCNN agent, sized for 2 CPU cores (cpp_rl/ppo.py):
# 64 envs x 32 steps = 2048 frames a rollout, 4 epochs of minibatches of 512, one Adam over the
# shared trunk, the actor and the value head. No replay buffer and no random warm-up (every
# frame is acted by the policy, whose log-probability and value the update reuses).
name: ppo
method: ppo
lr: 3.0e-4
gamma: 0.99
total_frames: 20000000
init_random_frames: 0
frames_per_batch: 2048
ppo:
  num_envs: 64
  epochs: 4
  minibatch_size: 512
  clip_epsilon: 0.2
  gae_lambda: 0.95
  entropy_coef: 0.01
  critic_coef: 0.5
  critic_loss: smooth_l1  # against l2: calmer clip fraction and KL, shorter paths (plate, 3 min)
  normalize_advantage: true
  max_grad_norm: 0.5
  max_ratio: 10.0
  value_heads: null
