# Weights & Biases (torchrl.record.loggers.WandbLogger), offline unless logger.mode=online;
# the run lies in <run dir>/logs/wandb (`wandb sync` uploads it later).
backend: wandb
project: cpp_rl
mode: offline
