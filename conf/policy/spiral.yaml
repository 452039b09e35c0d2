# @package _global_
# Spiral baseline (cpp_rl/policies/spiral.py): an Archimedean spiral out from the centre of the
# UV disk. It needs the disk map, so this preset selects it (global package, to override the uv
# group); uv=square on the command line wins and then fails with that fix.
defaults:
  - override /uv: disk
policy:
  name: spiral
  lane_spacing: null    # metres between turns; null: sponge long edge x (1 - overlap)
  overlap: null         # fraction of the swept width two neighbouring turns share; null: the
                        #   object's tuned object.baselines.spiral.overlap (conf/object/, from
                        #   benchmarks/paper/tune_baselines.py), else 0.1
  scale_quantile: 0.5   # metres -> UV through this quantile of the radial stretch |dS/dr|
  turn_step_deg: 15     # in-place turning near the centre, degrees a step (MuJoCo: 45 trips its tracking guard)
  step: null            # pose spacing in env.speed_unit; null: env.speed
  stop_coverage: 1.0    # evaluation: run the whole plan
