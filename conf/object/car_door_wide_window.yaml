# Car door outer panel, 1.0 x 0.9 m, with a large window hole, 0.84 x 0.459 m (the default door's
# is 0.8 x 0.351 m): 8 cm of panel behind it, 8.1 cm above it, 8 cm in front of it at the belt
# line narrowing to 6.2 cm at its top (the slanted front edge). Generated in code:
# cpp_rl.geometry.procedural.car_door; the window's edges are fractions of length and height.
name: car_door_wide_window
source: procedural
description: "Car door outer panel, 1.0 x 0.9 m, with a 0.84 x 0.46 m window hole"
shape: car_door
params:
  length: 1.0
  height: 0.9
  bulge: 0.04
  window_front: 0.08
  window_rear: 0.92
  window_bottom: 0.40
  window_top: 0.91
max_edge_length: 0.02
