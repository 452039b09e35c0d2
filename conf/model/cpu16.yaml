# The CPU default: SGCNN on 4 scales x 3 maps at 16x16, factor 2, windows sized to the UV
# domain (2 units wide): 1, 2, 4 and 8 UV units, so no scale lies inside the sponge's own
# footprint and the coarsest holds the whole domain wherever the agent is. Channels, features
# and heads halved against cpu32; with algo=sac_cpu (batch 128) an update costs about 0.1x
# cpu32's at batch 256 (benchmarks/speed/train_speed.py). model=paper64 algo=sac_paper is the
# paper's layout, for a GPU.
name: cpu16
maps:
  n_scales: 4
  factor: 2.0
  size: 16
  base_extent: 1.0
channels: [16, 32, 32, 32]
features: 128
heads: [128, 128]
channels_last: true
compile: false
