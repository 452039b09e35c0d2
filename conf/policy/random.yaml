# Random baseline (cpp_rl/policies/random.py): uniform random angular velocity each step through
# the env's kinematics; ends at the step limit (env.max_steps) or policy.stop_coverage.
name: random
turn_step_deg: null   # omega bound, degrees a step; null: env.max_turn_deg (the agent's 45)
step: null            # step length in env.speed_unit; null: env.speed
stop_coverage: 1.0
max_steps: null       # null: env.max_steps
