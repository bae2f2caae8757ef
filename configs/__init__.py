"""Hydra configs and domain layouts, shipped inside the package as ``eps_torchrl.configs``."""
