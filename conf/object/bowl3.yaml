# Object 3 (ShapeNet bowl): SPONGE dataset, file bowl_shapenet.obj in the data directory
name: bowl3
source: sponge
description: "Object 3 (ShapeNet bowl), bowl_shapenet.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.0}  # mujoco: 98.2 %, 0.38 m, 186 steps
  spiral: {overlap: 0.0}  # mujoco: 97.8 %, 0.49 m, 212 steps
