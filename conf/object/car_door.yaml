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
