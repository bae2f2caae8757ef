"""The one place that reads TorchRL internals: the in-flight step an exact resume needs, and
where a loaded replay storage keeps its data.

TorchRL's ``Collector.state_dict`` holds the policy and frame counters but not the step in
flight ("runtime env state is not generally serializable"): the carrier TensorDict that the
next ``env.step`` continues from, and the trajectory-id pool that numbers episodes. Without
them a resumed run restarts every episode and renumbers trajectories, so it is no longer the
same run. No public API exposes them (TorchRL 0.14), so this adapter reads the two private
attributes, and ``tests/test_collector_state.py`` fails loudly if TorchRL renames them.

A replay storage's ``load_state_dict`` keeps the loaded tensors on the device they were loaded
onto (checkpoints load onto the CPU), and its data is the private ``_storage``:
:func:`storage_on_its_device` moves it back where the storage keeps it.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.collectors import Collector

PRIVATE_ATTRIBUTES = ("_carrier", "_traj_pool")
STORAGE_ATTRIBUTE = "_storage"


class CollectorStateError(RuntimeError):
    """TorchRL's collector no longer has the attributes an exact resume needs."""


def _check(collector: Collector) -> None:
    missing = [name for name in PRIVATE_ATTRIBUTES if not hasattr(collector, name)]
    if missing:
        raise CollectorStateError(
            f"torchrl {getattr(__import__('torchrl'), '__version__', '?')}: Collector lacks {missing}; "
            "eps_torchrl.training.collector_state must follow TorchRL's new names for exact resume")


def collector_state(collector: Collector) -> dict[str, Any]:
    """Everything needed to continue ``collector`` exactly: its own state, the step in flight, the
    env's random generator (the env must offer ``rng_state``)."""
    _check(collector)
    return {
        "collector": collector.state_dict(),
        "carrier": collector._carrier.clone(),
        "traj_pool": collector._traj_pool.state_dict(),
        "env_rng": collector.env.rng_state(),
    }


def restore_collector_state(collector: Collector, state: dict[str, Any]) -> None:
    """Puts ``collector`` back where :func:`collector_state` found it."""
    _check(collector)
    collector.load_state_dict(state["collector"], strict=False)  # env buffers are layout constants
    # the checkpoint loaded onto the CPU; the carrier goes back where the collector keeps it
    collector._carrier = state["carrier"].to(collector.env.device).clone()
    collector._traj_pool.load_state_dict(state["traj_pool"])
    collector.env.set_rng_state(state["env_rng"])


def storage_on_its_device(storage: Any) -> None:
    """Moves a replay storage's loaded data onto the storage's own device (no-op where it is).

    Without it a run resumed with ``device=cuda`` would sample its batches on the CPU.
    """
    data, device = getattr(storage, STORAGE_ATTRIBUTE, None), getattr(storage, "device", None)
    if data is not None and device is not None and data.device != torch.device(device):
        setattr(storage, STORAGE_ATTRIBUTE, data.to(device))
