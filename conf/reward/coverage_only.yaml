# Ablation: no total-variation term.
name: coverage_only
coverage: 1.0
tv: 0.0
const: -0.1
collision: -10.0
area_weighted: false
turn: 0.0           # beyond the paper: cost per radian of heading turn, in the reward's unit
