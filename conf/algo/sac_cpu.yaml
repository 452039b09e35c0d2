# SAC sized for 2 CPU cores.
name: sac_cpu
lr: 3.0e-4
batch_size: 256
buffer_size: 200000
gamma: 0.99
tau: 0.005
total_frames: 300000
init_random_frames: 5000
frames_per_batch: 64
utd_ratio: 0.25
