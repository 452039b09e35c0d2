# Primary config of the main job `python -m cpp_rl.plan`: everything of config.yaml, with the
# outputs in outputs/plan. Pick the object, policy and contact backend on the command line:
#   python -m cpp_rl.plan object=bowl7 policy=zigzag contact=mujoco out=outputs/bowl7-zigzag
defaults:
  - config
  - _self_

out: outputs/plan
