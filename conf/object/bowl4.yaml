# Object 4 (ShapeNet bowl a): SPONGE dataset, file bowl_a_shapenet.obj in the data directory
name: bowl4
source: sponge
description: "Object 4 (ShapeNet bowl a), bowl_a_shapenet.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.15}  # mujoco: 95.2 %, 0.32 m, 198 steps
  spiral: {overlap: 0.0}  # mujoco: 99.3 %, 0.41 m, 198 steps
