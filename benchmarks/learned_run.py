"""Reads a finished learned-EPS navigation run: its config, human, final ``u^_H``, buffer and critic.

Shared by the benchmarks that look inside a run (``parked_reward.py``, ``surrogate_probe.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import SACLoss

from eps_torchrl.envs.domain import NavigationDomain
from eps_torchrl.humans import make_human
from eps_torchrl.humans.synthetic import SyntheticHuman
from eps_torchrl.modules import SurrogateReward
from eps_torchrl.training.checkpoint import load_checkpoint, restore_replay_buffer
from eps_torchrl.training.config import SYNTHETIC_HUMANS, resolved_bound
from eps_torchrl.training.factories import make_sac_updater
from eps_torchrl.training.run import sac_settings
from eps_torchrl.training.trained import preference_state


@dataclass
class LearnedRun:
    config: dict[str, Any]
    human: SyntheticHuman  # the run's human (default or unbiased), seed 0: the oracle's u_H
    reward: SurrogateReward  # the run's final u^_H
    data: TensorDictBase  # every written buffer transition, flat
    sample: TensorDictBase  # ``samples`` of them, drawn with ``seed`` (the normaliser's fit)
    bound: str  # the preferences.bound it trained with ("auto" resolved)
    updater_state: dict[str, Any]  # its final SAC updater, rebuilt only when asked (``critic``)

    @cached_property
    def critic(self) -> SACLoss:
        """Its final SAC loss module (twin Q-networks and their parameters)."""
        config = OmegaConf.merge({"world": "agent"}, self.config)
        settings = {**sac_settings(config), "updater": "torchrl"}  # the checkpoint is TorchRL's loss
        updater = make_sac_updater(NavigationDomain(self.human.layout).make_env(1, 0), **settings)
        updater.load_state_dict(self.updater_state)
        return updater.loss

    def q(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The critic's value, the minimum over its twin Q-networks (what SAC's actor maximises)."""
        loss, td = self.critic, TensorDict({"observation": obs, "action": action}, obs.shape[:-1])
        values = []
        for params in loss.qvalue_network_params.unbind(0):
            with params.to_module(loss.qvalue_network):
                values.append(loss.qvalue_network(td.clone())["state_action_value"].squeeze(-1))
        return torch.stack(values).min(0).values

    def u(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``u^_H``'s ensemble mean."""
        return self.reward.predict(obs, action)[0].mean(-1)


def load_learned_run(run: Path, samples: int = 4096, seed: int = 0) -> LearnedRun:
    """The run's parts; refuses oracle, Bradley-Terry and driving runs with a clear error."""
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    cfg = state["config"]
    p, domain = cfg["preferences"], cfg["domain"]["name"]
    if cfg.get("oracle") or p["model"] != "expectation" or domain not in ("d1", "d2", "d3", "d4"):
        raise ValueError(f"{run} is not a learned-EPS run on a navigation domain (domain={domain!r}, "
                         f"oracle={cfg.get('oracle')}, model={p['model']!r}); allowed: d1-d4, "
                         "oracle=false, model='expectation'")
    kind = cfg.get("human", {}).get("kind", "default")
    if kind not in SYNTHETIC_HUMANS:
        raise ValueError(f"{run} was labelled by human.kind={kind!r}, which has no oracle; allowed: "
                         f"{list(SYNTHETIC_HUMANS)}")
    human = make_human(domain, kind, seed=0)
    reward = SurrogateReward(2, 2, members=p["members"], obs_range=(0.0, float(human.layout.size)))
    reward.load_state_dict(preference_state(state)["reward"])
    storage = restore_replay_buffer(state).storage
    data = storage[: storage.shape[0]].reshape(-1)
    sample = data[torch.randperm(data.shape[0], generator=torch.Generator().manual_seed(seed))[:samples]]
    bound = resolved_bound(OmegaConf.merge({"preferences": {"bound": "none"}}, cfg))  # older runs: none
    return LearnedRun(cfg, human, reward, data, sample, bound, state["updater"])
