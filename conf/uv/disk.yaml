# Harmonic map onto the unit disk (paper Eq. 3), rasterised at resolution x resolution.
boundary: disk
resolution: 128
supersample: 4
snap_corners: false
weights: cotangent
