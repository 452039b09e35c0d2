# Object 5 (ShapeNet bowl b): SPONGE dataset, file bowl_b_shapenet.obj in the data directory
name: bowl5
source: sponge
description: "Object 5 (ShapeNet bowl b), bowl_b_shapenet.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.425}  # mujoco: 97.0 %, 0.68 m, 425 steps
  spiral: {overlap: 0.7}  # mujoco: 98.7 %, 1.19 m, 608 steps
