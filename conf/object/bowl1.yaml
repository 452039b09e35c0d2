# Object 1 (YCB bowl): SPONGE dataset, file bowl_ycb.obj in the data directory
name: bowl1
source: sponge
description: "Object 1 (YCB bowl), bowl_ycb.obj"
up_axis: "+y"
baselines:  # smallest policy.overlap reaching 95 % coverage (benchmarks/paper/tune_baselines.py)
  zigzag: {overlap: 0.0}  # mujoco: 97.8 %, 0.27 m, 182 steps
  spiral: {overlap: 0.0}  # mujoco: 100.0 %, 0.30 m, 158 steps
  sponge: {sponge_yaws: 12}  # mujoco: 98.6 %, 0.35 m, 235 steps; with 6 yaws a press folds the sponge at step 198
