# The fast batched contact model (cpp_rl/contact/footprint.py), calibrated against the MuJoCo
# simulation of record (benchmarks/calibrate_footprint.py; its fitted parameters are the
# defaults of FootprintParams). The MuJoCo keys below are kept so both presets share a schema,
# and the model follows three of them as the simulation does: press_depth, max_compression (the
# press limit's back-off) and normal_radius (the seated tool frame); set them on the command
# line (e.g. contact.max_compression=0) for both backends alike.
defaults:
  - mujoco
  - _self_
backend: footprint
