# The sponge backend reading its contacts' outlines from outline tables
# (cpp_rl/contact/sponge_table.py): the still presses of the quasi-static sponge on every 2nd
# pixel centre and 64 headings, each kept as its 16 support points in the tool plane and its
# depth range (relative to the contact point), built once per object on first use (about
# 262,000 still presses at R = 128, 20-30 minutes on 2 cores; cached under $CPP_RL_CACHE),
# then interpolated at each pose: no solve, no press limit, no state per env. Calibrated
# against MuJoCo like the solve (benchmarks/calibrate_sponge.py --outline 2 64 16).
defaults:
  - sponge
  - _self_
sponge_table: true
sponge_table_stride: 2
sponge_table_headings: 64
sponge_table_outline: 16
