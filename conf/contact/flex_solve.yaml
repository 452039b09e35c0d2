# The flex sponge of contact=flex solved every step instead of read from tables: each env slot
# keeps its sponge's state, a reset presses along the task's approach and a step takes a few
# Newton steps from the last state (cpp_rl/contact/flex/backend.py). Held-out IoU 0.835, area
# ratio 1.04 against MuJoCo (benchmarks/calibration/calibrate_flex.py); about 6,000 env steps/s
# at N = 64 on 2 cores, and no table to build: use it for a new object or sponge, or to follow
# the sponge's state along a path. It follows press_depth, max_compression, normal_radius,
# approach_height and contact_band as the simulation does.
defaults:
  - mujoco
  - _self_
backend: flex_solve
press: position        # the flex solve models the position press (Eq. 5); evaluate it with
                        # contact=mujoco contact.press=position
flex:
  basis: shipped        # reduced basis of the solve (basis.npz, a path; null: all 72 node
                        # coordinates in torch, slow)
  iterations: 3         # Newton steps a control step from the slot's last state
