# SGCNN on the CPU layout: 4 scales x 3 maps at 32x32, factor 4 (Jonnarth et al.); channels are
# totals over the 4 scale groups.
name: cpu32
maps:
  n_scales: 4
  factor: 4.0
  size: 32
channels: [32, 64, 64, 64]
features: 256
heads: [256, 256]
channels_last: true
compile: false
