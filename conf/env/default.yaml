# The batched coverage environment (cpp_rl/envs/coverage.py): UV kinematics and episodes.
num_envs: 16            # environments stepping together
speed: 0.02             # fixed linear speed a step, in speed_unit
speed_unit: uv          # uv (UV units) | metres (3D travel: UV step = speed / |J d|)
max_turn_deg: 45.0      # the action: angular velocity in [-45, 45] degrees a step (paper)
target_coverage: 0.95   # terminate at this ROI coverage (paper: 0.90-0.99)
max_steps: 1000         # truncate after this many steps
start: random           # random (uniform valid UV point and heading) | fixed
start_uv: [0.0, 0.0]
start_heading_deg: 0.0
