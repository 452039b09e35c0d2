# Harmonic map onto the square [-1, 1]^2 (paper Eq. 2), rasterised at resolution x resolution.
boundary: square
resolution: 128
supersample: 4      # sub-samples per pixel side for the pixel areas
snap_corners: false # true: the 4 sharpest boundary corners go to the UV corners
weights: cotangent  # falls back to uniform (Tutte) weights if any triangle flips
