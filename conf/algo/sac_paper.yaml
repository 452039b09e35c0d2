# The paper's SAC (Sec. IV-B): lr 3e-4, batch 256, buffer 1e6, gamma 0.99, automatic
# temperature, 2e6 steps. The buffer holds bit-packed coverage rasters + poses (~4.1 KiB a
# transition at R = 128, ~4.1 GB for 1e6) and builds the maps when sampling (for a GPU).
name: sac_paper
lr: 3.0e-4
batch_size: 256
buffer_size: 1000000
gamma: 0.99
tau: 0.005
init_alpha: 1.0
total_frames: 2000000
init_random_frames: 10000
frames_per_batch: 16
utd_ratio: 1.0
storage: packed
loss_function: l2
