# SAC sized for 2 CPU cores: the paper's lr, gamma and automatic temperature; batch 128, a
# buffer of uint8 maps (6 KiB a transition at cpu16's 4 x 3 x 16 x 16: no map building when
# sampling) and one update every 4 frames (benchmarks/speed/train_speed.py measures the rates).
name: sac_cpu
lr: 3.0e-4
batch_size: 128
buffer_size: 200000
gamma: 0.99
tau: 0.005
init_alpha: 1.0
total_frames: 2000000
init_random_frames: 4096
frames_per_batch: 64
utd_ratio: 0.25
storage: maps
loss_function: l2
# Sample efficiency (off by default; benchmarks/RESULTS.md, "Learners side by side", measures
# them): prior data from the baselines run in the training env, sampled beside the agent's own
# (RLPD), e.g. prior=[zigzag,frontier] prior_frames=50000; RLPD's critic; n-step returns.
prior: []
prior_frames: 0
prior_ratio: 0.5
critic_layer_norm: false
num_qvalue_nets: 2
n_step: 1
