# A stiffer, finer sponge (slower): 7 x 5 x 2 grid, Young's modulus 1e5 Pa.
defaults:
  - default
  - _self_
name: stiff
count: [9, 6, 3]
young: 1.0e5
damping: 0.02
