# Object 2 (YCB plate): SPONGE dataset, file plate_ycb.obj in the data directory
name: bowl2
source: sponge
description: "Object 2 (YCB plate), plate_ycb.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.25}  # mujoco: 97.4 %, 0.92 m, 461 steps
  spiral: {overlap: 0.525}  # mujoco: 96.5 %, 1.48 m, 591 steps
