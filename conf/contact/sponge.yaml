# The batched quasi-static sponge (cpp_rl/contact/sponge.py): the simulation's own flex sponge
# solved for static equilibrium against the coacd hulls at the task's handle targets (MuJoCo's
# elastic force in closed form, the hulls as a distance grid, a reduced basis), its vertex
# contacts turned into pixels by the task's rule. No MuJoCo call; calibrated against the
# simulation of record on its still presses (benchmarks/calibrate_footprint.py --backend
# sponge). The MuJoCo keys are shared; the model follows press_depth, max_compression,
# normal_radius, approach_height and contact_band as the simulation does.
defaults:
  - mujoco
  - _self_
backend: sponge
