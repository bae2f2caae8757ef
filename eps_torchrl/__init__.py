"""eps_torchrl: Explicable Policy Search on TorchRL."""

from eps_torchrl.envs import make_navigation, register_gym_envs

register_gym_envs()

__version__ = "0.1.0"
__all__ = ["make_navigation", "__version__"]
