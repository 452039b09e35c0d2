# cpp_rl main config. Groups:
#   object/  what to wipe: SPONGE objects bowl1..bowl10, procedural shapes, or object=mesh
#   uv/      the harmonic UV map (square | disk) and its raster resolution
#   sponge/  the deformable sponge (size, flex grid, elasticity, mass, friction)
#   contact/ the contact backend: mujoco (the simulation of record) | footprint (fast model) |
#            flex (the calibrated flex sponge on outline tables) | flex_solve (the same sponge
#            solved every step); cpp_rl/contact/__init__.py is the registry
#   env/     the batched coverage environment: speed, turn bound, termination, start poses
#   reward/  reward weights: paper | coverage_only | area
#   model/   SGCNN layout and its input maps: cpu16 (CPU default) | cpu32 | paper64
#   algo/    the learner (algo.method sac | ppo), its hyper-parameters and schedule:
#            sac_cpu | sac_paper | ppo
#   logger/  csv | wandb (offline by default) | none
#   policy/  planners for cpp_rl.plan: zigzag | spiral | sponge | random | sac
#   experiment/  whole-run presets, e.g. experiment=smoke
# The schema is cpp_rl/config.py: unknown keys and bad values fail when the config is composed.
defaults:
  - base_config
  - object: bowl_procedural
  - uv: square
  - sponge: default
  - contact: mujoco
  - env: default
  - reward: paper
  - model: cpu16
  - algo: sac_cpu
  - logger: csv
  - policy: zigzag
  - experiment: null
  - _self_
  - override hydra/job_logging: console

data_dir: null   # SPONGE meshes; null: $CPP_RL_DATA, else ~/.cache/cpp_rl/data/sponge
cache_dir: null  # maps and rasters; null: $CPP_RL_CACHE, else ~/.cache/cpp_rl
use_cache: true
out: outputs/inspect

hydra:
  output_subdir: null  # outputs go to `out`, written all-or-nothing
  run:
    dir: .
  job:
    chdir: false
