# Object 6 (ShapeNet bowl c): SPONGE dataset, file bowl_c_shapenet.obj in the data directory
name: bowl6
source: sponge
description: "Object 6 (ShapeNet bowl c), bowl_c_shapenet.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.65}  # mujoco: 99.4 %, 1.14 m, 669 steps
  spiral: {overlap: 0.3}  # mujoco: 97.6 %, 0.72 m, 327 steps
