"""The SPONGE baseline (Le et al., 2023): learned contact patches, then a TSP tour.

- :mod:`cpp_rl.sponge.dataset`: still presses of the MuJoCo sponge (the simulation of record) at
  random poses, cached per object; per press a local point cloud of the ROI around the press
  point in the tool frame, labelled with the pixels the sponge touched.
- :mod:`cpp_rl.sponge.pointnet`: the PointNet segmentation network predicting the contact
  probability of every point for a press point and yaw.
- :mod:`cpp_rl.sponge.train`: fitting and held-out scoring (IoU against the MuJoCo patches, a
  constant predictor and the footprint model).
- ``python -m cpp_rl.sponge generate|train|evaluate``: the command line.
- :mod:`cpp_rl.policies.sponge`: the planner (greedy patches until few points remain, then the
  TSP tour of :mod:`cpp_rl.policies.tsp`).
"""
