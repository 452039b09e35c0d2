# The sponge backend reading its presses from press tables (cpp_rl/contact/sponge_table.py):
# still presses of the quasi-static sponge on every 4th pixel centre and 32 headings, built
# once per object on first use (a few minutes at R = 128; cached under $CPP_RL_CACHE), then
# interpolated at each pose: no solve and no state per env. contact=sponge solves instead.
defaults:
  - sponge
  - _self_
sponge_table: true
