# SPONGE baseline (Le et al., 2023; cpp_rl/policies/sponge/): a PointNet predicts the contact
# patch of a press on the ROI's point cloud; presses are picked until fewer than
# sponge_min_uncovered points remain uncovered, then ordered by a TSP solver and joined by
# straight UV moves. Train the PointNet first (MuJoCo data, a few minutes):
#   python -m cpp_rl.policies.sponge generate && python -m cpp_rl.policies.sponge train
name: sponge
model_path: null          # the PointNet file; null: $CPP_RL_CACHE/sponge/pointnet.pt
sponge_points: 2048       # ROI point cloud to cover (raster pixels drawn uniformly)
sponge_min_uncovered: 10  # SPONGE: predict patches until fewer than 10 points remain
sponge_yaws: null         # yaws tried per press point, evenly over [-90, 90) degrees; null: the
                          # object's object.baselines.sponge.sponge_yaws, else 6
sponge_candidates: 4      # uncovered points tried per press (largest predicted gain kept)
sponge_max_presses: 200   # at most this many presses
sponge_tsp: lkh           # lkh (LKH-3 via elkai) | local (2-opt + or-opt)
sponge_heading: hold      # hold: the tool keeps its yaw between presses, turning on the way only
                          # as the next press needs | motion: faces each move (long edge across it)
sponge_yaw_tolerance: 0.1 # a press keeps the last press's yaw unless another adds > 10 % area
sponge_turn_cost: 0.02    # hold: the tour's cost of a turn, metres per radian (0: shortest tour)
sponge_steep_deg: 20      # hold: a move that would slide the sponge lengthwise where the surface
                          # tilts more than this faces its motion instead (null: every move holds)
sponge_plan_threshold: null  # predicted probability a point needs to count as covered in the
                          # plan; null: the model's threshold (higher: smaller patches, more overlap)
sponge_turn_at_centres: true  # motion: turn in place to each press's planned yaw
turn_step_deg: 15         # in-place turning, degrees a step (MuJoCo: 45 trips the tracking guard); null: env.max_turn_deg
step: null                # pose spacing in env.speed_unit; null: env.speed
stop_coverage: 1.0        # evaluation: run the whole plan
