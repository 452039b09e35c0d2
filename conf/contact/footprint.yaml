# The fast batched contact model (cpp_rl/contact/footprint.py), calibrated against the MuJoCo
# simulation of record (benchmarks/calibrate_footprint.py; its fitted parameters are the
# defaults of FootprintParams). The MuJoCo keys below are kept so both presets share a schema.
defaults:
  - mujoco
  - _self_
backend: footprint
