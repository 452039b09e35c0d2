# The paper's maps: 4 scales x 3 maps at 64x64, factor 2 (Fig. 2); Jonnarth et al.'s layout.
name: paper64
maps:
  n_scales: 4
  factor: 2.0
  size: 64
channels: [32, 64, 64, 64]
features: 256
heads: [256, 256]
channels_last: true
compile: false
