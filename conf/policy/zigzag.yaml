# Zigzag baseline (cpp_rl/policies/zigzag.py): lanes along u on the UV square (uv=square).
name: zigzag
lane_spacing: null    # metres; null: sponge long edge x (1 - overlap)
overlap: null         # fraction of the swept width two neighbouring lanes share; null: the object's
                      #   tuned object.baselines.zigzag.overlap (conf/object/, from
                      #   benchmarks/paper/tune_baselines.py), else 0.1
scale_quantile: 0.5   # metres -> UV through this quantile of |dS/dv| (0.5 median, 1.0 max)
end_margin: null      # lane ends' inset from the border (m); null: half the short edge x (1 - overlap)
turns: sharp          # sharp (turn in place at the corners, paper Fig. 4c) | arc (half circles)
turn_step_deg: 15     # in-place turning, degrees a step (MuJoCo: 45 trips the 30-degree tracking guard); null: env.max_turn_deg
step: null            # pose spacing in env.speed_unit; null: env.speed
stop_coverage: 1.0    # evaluation: run the whole plan
