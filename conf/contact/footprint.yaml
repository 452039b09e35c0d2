# The batched geometric footprint model (cpp_rl/contact/footprint.py): which pixels lie under the
# pressed sponge's rectangle, near its curled, press-limited bottom, facing it. The fastest
# backend (18,000-24,000 env steps/s at N = 64 on 2 cores) and the training default; held-out
# IoU 0.653 against MuJoCo's still presses, area ratio 0.93 (benchmarks/calibration/
# calibrate_footprint.py; its fitted parameters are FootprintParams' defaults). It follows three
# of the simulation's keys as the simulation does: press_depth, max_compression (the press
# limit's back-off) and normal_radius (the seated tool frame).
defaults:
  - mujoco
  - _self_
backend: footprint
