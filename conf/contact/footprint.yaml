# The batched geometric footprint model (cpp_rl/contact/footprint.py): which pixels lie under the
# pressed sponge's rectangle, near its curled bottom, facing it. The fastest backend
# (18,000-24,000 env steps/s at N = 64 on 2 cores) and the training default. For the
# simulation's force press (contact.press=force) it uses FORCE_PRESS_PARAMS: held-out IoU 0.774
# against MuJoCo's still presses, area ratio 0.99; for the position press (contact.press=position)
# FootprintParams' defaults with the simulation's press_depth and max_compression: IoU 0.653,
# area ratio 0.93 (benchmarks/calibration/calibrate_footprint.py). Either way it seats the tool
# as the simulation does (normal_radius).
defaults:
  - mujoco
  - _self_
backend: footprint
