"""The braking scenario as a TorchRL env: TorchRL's ``GymWrapper``, the step features in the
tensordict, a flat observation, and the scene's state for exact resume.

``GymWrapper``'s default info reader fails on highway-env's plain Python info values, so
:class:`DrivingInfoReader` turns them into arrays first; batches of envs use ``SerialEnv``
(highway-env's nested info defeats gymnasium's vector envs), even for one env.
"""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Unbounded
from torchrl.envs import FlattenObservation, GymWrapper, SerialEnv, TransformedEnv
from torchrl.envs.gym_like import default_info_dict_reader

from eps_torchrl.envs.highway.features import FEATURES
from eps_torchrl.envs.highway.scenario import make_highway

INFO_SPEC = {
    "features": Unbounded(shape=(len(FEATURES),)), "speed": Unbounded(shape=(1,)),
    "dry_speed": Unbounded(shape=(1,)), "crashed": Binary(n=1, dtype=torch.bool),
    "success": Binary(n=1, dtype=torch.bool),
}


class DrivingInfoReader(default_info_dict_reader):
    """Reads the scenario's info keys into the tensordict (plain floats and bools included)."""

    def __init__(self) -> None:
        super().__init__(list(INFO_SPEC), spec=INFO_SPEC)

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        arrays = {k: np.asarray(info_dict[k], dtype=np.float32 if k in ("speed", "dry_speed") else None)
                  .reshape(INFO_SPEC[k].shape) for k in INFO_SPEC if k in info_dict}
        return super().__call__(arrays, tensordict)


class DrivingEnv(TransformedEnv):
    """A batch of braking scenarios with flat observations ``[V*F]`` and one-hot actions.

    ``horizon`` is the number of decisions in a drive; ``FAILURE_KEY`` names the crash flag
    the evaluation counts as a failure; ``rng_state`` pickles each scene (vehicles, clock and
    generator), so a checkpoint taken mid-drive resumes exactly.
    """

    FAILURE_KEY = "crashed"

    @property
    def scenes(self) -> list:
        """The unwrapped highway-env scenes, one per sub-env."""
        base = self.base_env
        if base.is_closed:  # SerialEnv makes its envs on first use
            base.start()
        return [e._env.unwrapped for e in base._envs]

    @property
    def horizon(self) -> int:
        cfg = self.scenes[0].config
        return int(round(cfg["duration"] * cfg["policy_frequency"]))

    def rng_state(self) -> torch.Tensor:
        if self.base_env.is_closed:
            raise RuntimeError("the driving env was closed, so its scenes are gone; save before closing it")
        scenes = [{k: getattr(s, k) for k in ("road", "controlled_vehicles", "lead", "time", "steps", "done")}
                  | {"np_random": s.np_random.bit_generator.state} for s in self.scenes]
        return torch.frombuffer(bytearray(pickle.dumps(scenes)), dtype=torch.uint8)

    def set_rng_state(self, state: torch.Tensor) -> None:
        for scene, saved in zip(self.scenes, pickle.loads(state.numpy().tobytes()), strict=True):
            scene.np_random.bit_generator.state = saved.pop("np_random")
            for key, value in saved.items():
                setattr(scene, key, value)
            scene.road.np_random = scene.np_random  # one generator, shared as the scene made it
            scene.define_spaces()  # re-links the observation and action to the restored ego


def _wrapped(road: str, seed: int, config: dict[str, Any]) -> GymWrapper:
    env = GymWrapper(make_highway(road, **config))
    env.set_info_dict_reader(DrivingInfoReader())
    env.set_seed(seed)
    return env


def make_driving_env(road: str = "sleet", num_envs: int = 1, seed: int = 0, **config: Any) -> DrivingEnv:
    """``num_envs`` braking scenarios on ``road`` as one TorchRL env (``config`` overrides keys)."""
    if num_envs < 1:
        raise ValueError(f"num_envs={num_envs} must be >= 1")
    # Always batched ([num_envs], as the navigation envs), so the replay buffer sees [time, env].
    base = SerialEnv(num_envs, [lambda i=i: _wrapped(road, seed + i, config) for i in range(num_envs)])
    return DrivingEnv(base, FlattenObservation(-2, -1, in_keys=["observation"], allow_positive_dim=False))
