"""Navigation domains D1-D4: layouts as data, swappable motion, batched TorchRL env, gymnasium env."""

from eps_torchrl.envs.domains import available_domains, load_layout, make_navigation
from eps_torchrl.envs.gym_env import NavigationGymEnv, register_gym_envs
from eps_torchrl.envs.layout import Layout, LayoutError
from eps_torchrl.envs.motion import MotionModel, TerrainMotion, decode_action
from eps_torchrl.envs.navigation import NavigationEnv
from eps_torchrl.envs.world import NavigationWorld, Transition

__all__ = [
    "Layout", "LayoutError", "MotionModel", "NavigationEnv", "NavigationGymEnv",
    "NavigationWorld", "TerrainMotion", "Transition", "available_domains", "decode_action",
    "load_layout", "make_navigation", "register_gym_envs",
]
