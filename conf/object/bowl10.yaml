# Object 10 (ShapeNet plate a): SPONGE dataset, file plate_a_shapenet.obj in the data directory
name: bowl10
source: sponge
description: "Object 10 (ShapeNet plate a), plate_a_shapenet.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.0}  # mujoco: 96.1 %, 0.78 m, 319 steps
  spiral: {overlap: 0.075}  # mujoco: 95.5 %, 1.08 m, 354 steps
