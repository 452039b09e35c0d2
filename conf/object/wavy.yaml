# Wavy patch, 25 x 25 cm, 1 cm amplitude (generated in code: cpp_rl.geometry.procedural.wavy)
name: wavy
source: procedural
description: "Wavy patch, 25 x 25 cm, 1 cm amplitude"
shape: wavy
params:
  size: 0.25
  amplitude: 0.01
  wavelength: 0.15
