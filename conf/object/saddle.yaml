# Saddle patch z = c (x^2 - y^2), 25 x 25 cm (generated in code: cpp_rl.geometry.procedural.saddle)
name: saddle
source: procedural
description: "Saddle patch z = c (x^2 - y^2), 25 x 25 cm"
shape: saddle
params:
  size: 0.25
  curvature: 1.0
