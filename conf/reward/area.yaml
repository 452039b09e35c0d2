# The paper's weights with the new coverage counted in area-weighted pixels (each pixel weighs
# its 3D area over the mean pixel's: 3D-faithful on distorted maps); the TV, the step cost and
# the collision stay in the paper's pixel units, so the terms keep the paper's balance.
name: area
coverage: 1.0
tv: 0.5
const: -0.1
collision: -10.0
area_weighted: true
turn: 0.0           # beyond the paper: cost per radian of heading turn, in the reward's unit
