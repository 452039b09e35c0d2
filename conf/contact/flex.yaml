# The calibrated flex backend (cpp_rl/contact/flex/): the simulation's own flex sponge solved
# for static equilibrium against the coacd hulls, each still press read from outline tables
# (its contacts' outline on a lattice of poses), the contacts turned into pixels by the task's
# own rule. Within the calibration bounds: held-out IoU 0.809, area ratio 0.99 against MuJoCo
# (benchmarks/calibration/calibrate_flex.py --outline 2 64 16); about 20,000 env steps/s at
# N = 64 on 2 cores. Use it to train on the simulation's contact at the footprint model's
# speed. The tables are built once per object on first use (about 262,000 still presses at
# R = 128, 20-30 minutes on 2 cores) and cached under $CPP_RL_CACHE/flex_table. It follows
# press_depth, max_compression, normal_radius, approach_height and contact_band as the
# simulation does.
defaults:
  - mujoco
  - _self_
backend: flex
press: position        # the flex solve models the position press (Eq. 5); evaluate it with
                        # contact=mujoco contact.press=position
flex:
  basis: shipped        # reduced basis of the solve that builds the tables (basis.npz, or a path)
  table_stride: 2       # table points on every 2nd pixel centre in u and v
  table_headings: 64    # ... and 64 headings, interpolated trilinearly
  table_outline: 16     # each still press kept as its contacts' support in 16 directions
