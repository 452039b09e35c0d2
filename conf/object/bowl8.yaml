# Object 8 (ShapeNet bowl e): SPONGE dataset, file bowl_e_shapenet.obj in the data directory
name: bowl8
source: sponge
description: "Object 8 (ShapeNet bowl e), bowl_e_shapenet.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.275}  # mujoco: 97.4 %, 0.89 m, 429 steps
  spiral: {overlap: 0.425}  # mujoco: 95.1 %, 1.15 m, 444 steps
