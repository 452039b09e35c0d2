# Flat disk, radius 10 cm (generated in code: cpp_rl.geometry.procedural.disk_plate)
name: disk_plate
source: procedural
description: "Flat disk, radius 10 cm"
shape: disk_plate
params:
  radius: 0.1
