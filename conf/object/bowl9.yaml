# Object 9 (ShapeNet bowl f): SPONGE dataset, file bowl_f_shapenet.obj in the data directory
name: bowl9
source: sponge
description: "Object 9 (ShapeNet bowl f), bowl_f_shapenet.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.0}  # mujoco: 100.0 %, 0.76 m, 319 steps
  spiral: {overlap: 0.0}  # mujoco: 100.0 %, 0.92 m, 296 steps
