# Curved window pane, 60 x 45 cm (generated in code: cpp_rl.geometry.procedural.window)
name: window
source: procedural
description: "Curved window pane, 60 x 45 cm"
shape: window
params:
  width: 0.6
  height: 0.45
  sag: 0.03
max_edge_length: 0.015
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.15}  # mujoco: 98.7 %, 3.55 m, 681 steps
  spiral: {overlap: 0.25}  # mujoco: 95.1 %, 4.35 m, 750 steps
