# Object 7 (ShapeNet bowl d): SPONGE dataset, file bowl_d_shapenet.obj in the data directory
name: bowl7
source: sponge
description: "Object 7 (ShapeNet bowl d), bowl_d_shapenet.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.6}  # mujoco: 96.3 %, 2.42 m, 897 steps
  spiral: {overlap: 0.75}  # mujoco: 95.3 %, 3.49 m, 1095 steps
