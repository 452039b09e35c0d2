# Parametric bowl (spherical cap, radius 9 cm, depth 6 cm) (generated in code: cpp_rl.geometry.procedural.bowl)
name: bowl_procedural
source: procedural
description: "Parametric bowl (spherical cap, radius 9 cm, depth 6 cm)"
shape: bowl
params:
  radius: 0.09
  depth: 0.06
  profile: spherical
