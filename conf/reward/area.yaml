# Newly covered ROI area fraction instead of pixel counts (3D-faithful on distorted maps).
name: area
coverage: 100.0     # per percent of the ROI area
tv: 0.5
const: -0.1
collision: -10.0
area_weighted: true
