# A trained agent (cpp_rl/policies/sac.py; SAC or PPO, the same actor): a shipped one by name,
#   python -m cpp_rl.plan object=bowl7 policy=sac policy.agent=bowl7
# or the checkpoint.pt / best.pt of a training run,
#   python -m cpp_rl.plan policy=sac policy.checkpoint=outputs/train/bowl3/DATE/checkpoint.pt
# It builds the training maps from the state and advances with the env's kinematics
# (env.speed, env.speed_unit); use the env settings the agent was trained with.
name: sac
checkpoint: null
agent: null   # a shipped agent by name (python -m cpp_rl.agents lists them), e.g. bowl7, generalist
deterministic: true   # the actor's mean action; false: a sample drawn from the episode seed
stop_coverage: ${env.target_coverage}   # the agent stops where its training episodes ended
