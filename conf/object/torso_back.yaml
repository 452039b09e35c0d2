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
