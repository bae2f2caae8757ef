"""A plain per-step gymnasium env of the navigation domains, for users outside TorchRL.

It calls the same :class:`~eps_torchrl.envs.world.NavigationWorld` as the batched env with a
batch of one, so both run identical dynamics (the throughput benchmark compares the two).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from eps_torchrl.envs.domains import load_layout
from eps_torchrl.envs.world import NavigationWorld


class NavigationGymEnv(gym.Env):
    """One navigation agent with the gymnasium API (``float32`` observations and actions)."""

    metadata = {"render_modes": []}

    def __init__(self, domain: str = "d1") -> None:
        self.world = NavigationWorld(load_layout(domain))
        self.layout = self.world.layout
        size = float(self.layout.size)
        self.observation_space = gym.spaces.Box(0.0, size, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._rng = torch.Generator()
        self._pos = self.world.start.unsqueeze(0).clone()
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self._rng.manual_seed(seed)
        self._pos = self.world.reset_positions(1, self._rng)
        self._steps = 0
        return self._pos[0].numpy().copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        act = torch.as_tensor(np.asarray(action, dtype=np.float32)).reshape(1, 2)
        out = self.world.step(self._pos, act, self._rng)
        self._pos, self._steps = out.next_pos, self._steps + 1
        terminated = bool(out.at_goal[0] or out.in_pit[0])
        truncated = self._steps >= self.layout.horizon and not terminated
        info = {"success": bool(out.at_goal[0]), "pit": bool(out.in_pit[0])}
        return self._pos[0].numpy().copy(), float(out.reward[0]), terminated, truncated, info


def register_gym_envs() -> None:
    """Registers ``eps_torchrl/NavD1-v0`` .. ``NavD4-v0`` and the driving scenario (idempotent).

    ``eps_torchrl/BrakingHighway-v0`` (dry) and ``BrakingHighwaySleet-v0`` name their entry
    point by string, so registering needs no highway-env; making one needs the extra.
    """
    for n in (1, 2, 3, 4):
        env_id = f"eps_torchrl/NavD{n}-v0"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=NavigationGymEnv, kwargs={"domain": f"d{n}"})
    driving = (("eps_torchrl/BrakingHighway-v0", "dry"), ("eps_torchrl/BrakingHighwaySleet-v0", "sleet"))
    for env_id, road in driving:
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="eps_torchrl.envs.highway.scenario:make_highway",
                         kwargs={"road": road})
