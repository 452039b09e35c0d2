# Flat square plate, 20 x 20 cm (generated in code: cpp_rl.geometry.procedural.plate)
name: plate
source: procedural
description: "Flat square plate, 20 x 20 cm"
shape: plate
params:
  size: 0.2
