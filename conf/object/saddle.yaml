# Saddle patch z = c (x^2 - y^2), 25 x 25 cm (generated in code: cpp_rl.geometry.procedural.saddle)
name: saddle
source: procedural
description: "Saddle patch z = c (x^2 - y^2), 25 x 25 cm"
shape: saddle
params:
  size: 0.25
  curvature: 1.0
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.0}  # mujoco: 95.3 %, 0.73 m, 313 steps
  spiral: {overlap: 0.325}  # mujoco: 95.2 %, 1.14 m, 416 steps
