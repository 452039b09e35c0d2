"""The SPONGE baseline (Le et al., 2023): learned contact patches, then a TSP tour.

A PointNet predicts, on the ROI's point cloud around a press point, which points the sponge
touches when pressed there at a given yaw; presses are then picked greedily (the one covering
the most new area, until fewer than ``policy.sponge_min_uncovered`` points remain uncovered)
and visited in the order of a TSP tour (LKH-3, or SPONGE's own 2-opt) through their centres.
It runs as ``policy=sponge`` (:class:`cpp_rl.policies.sponge.planner.SpongePolicy`, registered
in :mod:`cpp_rl.policies.registry`).

- :mod:`~cpp_rl.policies.sponge.dataset`: still presses of the MuJoCo sponge (the simulation of
  record) at random poses, cached per object in ``$CPP_RL_CACHE/sponge/``; per press the ROI's
  local point cloud around the press point in the tool frame, labelled with the pixels the
  sponge touched.
- :mod:`~cpp_rl.policies.sponge.pointnet`: the PointNet segmentation network predicting every
  point's contact probability for a press point and yaw.
- :mod:`~cpp_rl.policies.sponge.train`: fitting and held-out scoring (IoU against the MuJoCo
  patches, a constant predictor and the footprint model); the model is
  ``$CPP_RL_CACHE/sponge/pointnet.pt``.
- :mod:`~cpp_rl.policies.sponge.planner`: the policy (greedy patches, then the tour).
- :mod:`~cpp_rl.policies.sponge.tsp`: the TSP solvers (LKH-3 via ``elkai``, 2-opt + or-opt).

The command line trains the predictor before the policy can run::

    python -m cpp_rl.policies.sponge generate   # MuJoCo presses on the training objects, cached
    python -m cpp_rl.policies.sponge train      # fit the PointNet, score it on held-out objects
    python -m cpp_rl.policies.sponge evaluate   # score a saved model on held-out presses
"""
