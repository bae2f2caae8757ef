backend: wandb
mode: offline   # logger.mode=online for live dashboards
project: eps_torchrl
