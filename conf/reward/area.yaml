# The paper's weights with the coverage gain and the total variation both in ROI fractions
# (area-weighted pixels; V over the ROI's pixel count) instead of pixels: 3D-faithful on
# distorted maps. reward.scale (sweep) divides by a fresh step's gain in the same unit.
name: area
coverage: 1.0
tv: 0.5
const: -0.1
collision: -10.0
area_weighted: true
