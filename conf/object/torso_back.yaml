# Human back lying prone, 40 x 50 cm (generated in code: cpp_rl.geometry.procedural.torso_back)
name: torso_back
source: procedural
description: "Human back lying prone, 40 x 50 cm"
shape: torso_back
params:
  width: 0.4
  length: 0.5
  bulge: 0.06
max_edge_length: 0.012
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.125}  # mujoco: 95.4 %, 2.36 m, 645 steps
  spiral: {overlap: 0.275}  # mujoco: 95.0 %, 3.17 m, 659 steps
