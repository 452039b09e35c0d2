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
