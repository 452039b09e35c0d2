# Primary config of `python -m cpp_rl.train` (cpp_rl/train.py): conf/config.yaml plus
#   - the footprint contact backend (the fastest; calibrated against MuJoCo, IoU 0.77);
#     contact=flex selects the calibrated flex sponge of the position press on outline tables (IoU 0.809, about
#     the footprint's speed; tables built once per object), contact=flex_solve the same sponge
#     solved every step (IoU 0.835, 3-4x slower) and contact=mujoco the simulation of record;
#   - a real run directory: checkpoint.pt, logs/, .hydra/ (composed config), summary.json.
#     A run directory that holds a checkpoint is resumed (train.resume=false starts afresh).
# Presets: model=cpu16|cpu32|paper64, algo=sac_cpu|sac_paper, logger=csv|wandb|none,
# experiment=smoke (end to end in under 2 minutes on 2 cores).
defaults:
  - config
  - override contact: footprint
  - _self_

hydra:
  output_subdir: .hydra
  run:
    dir: outputs/train/${object.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/train/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${object.name}_${reward.name}
  job:
    chdir: false
