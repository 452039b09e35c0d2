# Car door outer panel, 1.0 x 0.9 m, with a window hole (generated in code: cpp_rl.geometry.procedural.car_door)
name: car_door
source: procedural
description: "Car door outer panel, 1.0 x 0.9 m, with a window hole"
shape: car_door
params:
  length: 1.0
  height: 0.9
  bulge: 0.04
max_edge_length: 0.02
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.075}  # mujoco: 95.1 %, 7.34 m, 931 steps
  spiral: {overlap: 0.125}  # mujoco: 95.5 %, 9.87 m, 1091 steps
