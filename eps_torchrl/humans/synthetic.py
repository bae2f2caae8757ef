"""Synthetic humans: a believed world ``(T_H, R_H)``, her segment score ``S_H`` and her answers.

She scores a segment by its log-likelihood under her expectation (docs/method.md),
``S_H = sum_t gamma_m^(k-1-t) * (R_H(s_t, a_t) + log T_H(s_{t+1} | s_t, a_t))`` with
``R_H = r_A`` (the realised reward), and prefers the higher score with rationality ``beta``.
The irrationalities of preference-learning benchmarks are options: mistakes, "equally good"
below a score gap, skipping when neither segment meets a threshold, myopic discounting.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch
import yaml
from tensordict import TensorDictBase

from eps_torchrl.envs.domains import load_layout
from eps_torchrl.envs.layout import WALL, Layout
from eps_torchrl.envs.motion import MotionModel, TerrainMotion, blocked_probability
from eps_torchrl.envs.world import NavigationWorld
from eps_torchrl.humans.belief import BeliefMotion, gaussian_kl
from eps_torchrl.humans.scoring import LabelerSettings, ScoringLabeler

SEGMENT_KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"))


class SyntheticHuman(ScoringLabeler):
    """A simulated person who answers segment-pair queries from her believed world.

    Args:
        layout: the domain (gives the agent's true dynamics for the oracle).
        belief: her believed motion ``T_H`` (the true motion for an unbiased human).
        settings, name, seed: as :class:`ScoringLabeler`.
    """

    segment_keys = SEGMENT_KEYS

    def __init__(self, layout: Layout, belief: MotionModel, settings: LabelerSettings | None = None,
                 name: str = "synthetic", seed: int = 0) -> None:
        super().__init__(settings, name, seed)
        self.layout, self.belief = layout, belief
        self.world = NavigationWorld(layout)

    # ------------------------------------------------------------------ scores
    def belief_log_prob(self, segments: TensorDictBase) -> torch.Tensor:
        """Her ``log T_H(s'|s,a)`` per step ``[..., k]``."""
        self.check_segments(segments)
        return self.belief.log_prob(segments["observation"], segments["action"],
                                    segments["next", "observation"])

    def step_scores(self, segments: TensorDictBase) -> torch.Tensor:
        """Per-step ``R_H + log T_H(s'|s,a)`` of segments ``[..., k]`` -> ``[..., k]``."""
        return segments["next", "reward"].squeeze(-1) + self.belief_log_prob(segments)

    # ------------------------------------------------------------------ oracle
    @torch.no_grad()
    def oracle_surrogate(self, pos: torch.Tensor, action: torch.Tensor, samples: int = 256,
                         seed: int = 0) -> torch.Tensor:
        """Exact-model ``u_H(s, a) = E_{s' ~ T_A}[R_H + log T_H(s'|s,a) - log T_A(s'|s,a)]``.

        Both motions are censored by the walls (a move into a wall leaves the agent in place:
        an atom, see :func:`~eps_torchrl.envs.motion.censored_log_prob`), so the KL is finite
        and an unbiased human has ``u_H = E[R_H]`` exactly. Away from walls this is
        ``E[R_H] - KL(N_A || N_H)`` in closed form; the walls' share is exact for the atom and
        a Monte-Carlo mean over ``samples`` proposals for the rest, as is ``E[R_H]`` (walls,
        pit and goal included). The learned ``u^_H`` estimates the same quantity when ``T^_A``
        is censored by the same walls. Computed on the CPU, where her models live; the result
        goes back to ``pos``'s device.
        """
        device, pos, action = pos.device, pos.cpu(), action.cpu()
        mean_a, std_a = self.world.motion(pos, action)
        mean_h, std_h = self.belief(pos, action)
        g = torch.Generator(device=pos.device).manual_seed(seed)
        rep_pos = pos.unsqueeze(0).expand(samples, *pos.shape)
        rep_act = action.unsqueeze(0).expand(samples, *action.shape)
        reward = self.world.step(rep_pos, rep_act, g).reward.mean(0)
        # Moves into walls: swap their Gaussian share of -KL for the stay atom's.
        proposal = mean_a + std_a * torch.randn((samples, *mean_a.shape), generator=g, device=pos.device)
        blocked = self.world.cell_kind(proposal) == WALL
        her, true = torch.distributions.Normal(mean_h, std_h), torch.distributions.Normal(mean_a, std_a)
        gaussian_share = (blocked * (her.log_prob(proposal).sum(-1) - true.log_prob(proposal).sum(-1))).mean(0)
        p_stay = blocked_probability(mean_a, std_a, self.world.motion.walls)
        her_stay = blocked_probability(mean_h, std_h, self.world.motion.walls)
        atom_share = p_stay * (her_stay.log() - p_stay.log())
        return (reward - gaussian_kl(mean_a, std_a, mean_h, std_h) - gaussian_share + atom_share).to(device)


# ---------------------------------------------------------------------- factories
def belief_dir() -> Path:
    """The folder of shipped beliefs (``configs/belief/<domain>.yaml``)."""
    from importlib import resources

    return Path(str(resources.files("eps_torchrl.configs") / "belief"))


def make_belief(layout: Layout, spec: Mapping[str, Any] | None) -> MotionModel:
    """Her belief from a config mapping; ``None`` or empty -> the agent's true motion."""
    if not spec:
        return TerrainMotion(layout)
    fear = dict(spec.get("pit_fear") or {})
    return BeliefMotion(layout, terrain=spec.get("terrain"),
                        pit_fear_amplitude=float(fear.get("amplitude", 0.0)),
                        pit_fear_length=float(fear.get("length", 1.0)))


def load_belief(belief: Mapping[str, Any] | str | Path) -> Mapping[str, Any]:
    """A belief spec from a mapping (``terrain``, ``pit_fear``; bare or under ``belief:``) or
    from a yaml file holding one, as ``configs/belief/<domain>.yaml`` does."""
    if isinstance(belief, (str, Path)):
        path = Path(belief)
        if not path.is_file():
            raise ValueError(f"belief={str(belief)!r} is not a file; allowed: a mapping with 'terrain' "
                             "and/or 'pit_fear', or a yaml file holding one")
        belief = yaml.safe_load(path.read_text()) or {}
    if not isinstance(belief, Mapping):
        raise ValueError(f"belief={belief!r} is not allowed; allowed: a mapping with 'terrain' and/or "
                         "'pit_fear', or a yaml file holding one")
    spec = dict(belief.get("belief", belief) or {})
    unknown = sorted(set(spec) - {"terrain", "pit_fear"})
    if unknown:
        raise ValueError(f"belief has unknown key(s) {unknown}; allowed: ['pit_fear', 'terrain']")
    return spec


def make_human(domain: str | Layout, human: str = "default", seed: int = 0,
               belief: Mapping[str, Any] | str | Path | None = None, **labeler: Any) -> SyntheticHuman:
    """The domain's default human, ``"unbiased"`` (``T_H = T_A``), or a biased human of your own.

    Args:
        domain: a shipped name, a layout file or mapping, or a :class:`Layout`.
        human: ``"default"`` (her belief from ``belief``, else the shipped
            ``configs/belief/<domain>.yaml``) or ``"unbiased"``.
        seed: seed of her answers.
        belief: her believed dynamics for ``human="default"``: a mapping such as
            ``{"terrain": {"ice": {"noise": 0.6}}, "pit_fear": {"amplitude": 0.5, "length": 1.0}}``
            or a yaml file holding one; needed for a layout that ships no belief.
        **labeler: her labeler settings, e.g. ``beta=2.0, mistake_rate=0.1``.

    Examples:
        >>> her = make_human(my_layout, belief={"terrain": {"mud": {"speed_factor": 0.1}}})
    """
    layout = load_layout(domain)
    if human == "unbiased":
        if belief is not None:
            raise ValueError("belief=... is not allowed with human='unbiased' (her belief is the agent's "
                             "true motion); allowed: human='default'")
        spec: Mapping[str, Any] | None = None
    elif human == "default":
        if belief is None:
            path = belief_dir() / f"{layout.name}.yaml"
            if not path.is_file():
                raise ValueError(f"no default human for domain {layout.name!r}; allowed: pass her belief "
                                 "(make_human(..., belief={'terrain': ..., 'pit_fear': ...}), or human.belief= "
                                 "in a recipe) or human='unbiased'")
            belief = path
        spec = load_belief(belief)
    else:
        raise ValueError(f"human={human!r} is not allowed; allowed: 'default', 'unbiased'")
    allowed = {f.name for f in fields(LabelerSettings)}
    settings = dict(labeler)
    unknown = sorted(set(settings) - allowed)
    if unknown:
        raise ValueError(f"unknown labeler setting(s) {unknown}; allowed: {sorted(allowed)}")
    return SyntheticHuman(layout, make_belief(layout, spec), LabelerSettings(**settings),
                          name=f"{layout.name}-{human}", seed=seed)
