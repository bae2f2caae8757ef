"""One interface for a domain: its envs, what its learners model, its humans, measures and figures.

Training and evaluation talk to a domain only through :class:`Domain`, so a new kind of domain
is one class, not branches through the recipes. :class:`NavigationDomain` (the grid layouts)
and :class:`~eps_torchrl.envs.highway.domain.DrivingDomain` implement it; :func:`load_domain`
picks one from a config mapping's ``kind``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.record.loggers import Logger

from eps_torchrl.envs.domains import load_layout, make_navigation
from eps_torchrl.envs.layout import Layout
from eps_torchrl.envs.motion import MotionModel

WORLDS = ("agent", "human")


@runtime_checkable
class Domain(Protocol):
    """What training and evaluation need of a domain.

    Attributes:
        name: the domain's name (run folders, eval.json).
        horizon: steps in one episode.
        failure_key: the ``("next", key)`` flag of a failed episode (``"pit"``, ``"crash"``).
        discrete_actions: one-hot actions (SAC uses ``DiscreteSACLoss``; nothing stacks).
        human_reward_is_task_reward: her ``R_H`` equals ``r_A`` (only her belief is biased), so
            ``u_H <= r_A`` and the reshaped reward may be bounded by the task reward.
        unsupported: features the domain cannot offer, each with the reason (``"oracle"``,
            ``"people"``, ``"paths"``, ``"policy_shaping"``, ``"task_reward_bound"``); the config
            checks read it.

    Evaluation envs carry a ``horizon`` and every env writes ``("next", "success")`` and
    ``("next", failure_key)``. A domain people can label also offers ``web_clips()``.
    """

    name: str
    horizon: int
    failure_key: str
    discrete_actions: bool
    human_reward_is_task_reward: bool
    unsupported: Mapping[str, str]

    def check_available(self) -> None:
        """Raises ImportError naming what to install when the domain's envs need more."""

    def make_env(self, num_envs: int, seed: int, *, world: str = "agent", exploring_starts: float = 0.0,
                 device: str = "cpu", belief: Any = None) -> EnvBase:
        """The batched training env (``world="human"``: the dynamics her belief holds)."""

    def make_eval_env(self, num_envs: int, seed: int, *, world: str = "agent", device: str = "cpu",
                      belief: Any = None) -> EnvBase:
        """A batched env for deterministic evaluation episodes."""

    def make_learners(self, model: str, members: int) -> tuple[Any, Any]:
        """``(T^_A, u^_H)`` sized for the domain (``T^_A`` is ``None`` unless ``model="expectation"``)."""

    def human(self, kind: str, seed: int, belief: Any = None, **settings: Any) -> Any:
        """The synthetic human whose scores the measures use (explicability, held-out accuracy)."""

    def labeler(self, kind: str, seed: int, belief: Any = None, **settings: Any) -> Any:
        """Who answers training queries when the answers are synthetic (a human or a rater panel)."""

    def default_human(self, seed: int = 0) -> Any | None:
        """The human SAC's episodes are scored by, or ``None`` where the domain has none."""

    def episode_measures(self, episodes: TensorDictBase) -> dict[str, float]:
        """Measures of evaluation episodes every method reports (beyond return and success)."""

    def save_figures(self, run_dir: Path, episodes: TensorDictBase, title: str,
                     policy: TensorDictModuleBase, logger: Logger | None, step: int, seed: int) -> None:
        """The run's pictures of its final evaluation (a path map, a drive's GIF)."""

    def save_believed_figures(self, run_dir: Path, episodes: TensorDictBase) -> None:
        """The pictures of the policy in her believed world (``world=human`` runs)."""

    def evaluation_figure(self, episodes: TensorDictBase, title: str) -> Any | None:
        """A matplotlib figure of one evaluation's episodes, logged at every evaluation (or None)."""

    def pair_picture(self, first: torch.Tensor, second: torch.Tensor) -> Any | None:
        """A small RGB array of a query pair, from its segments' positions ``[k + 1, 2]`` (or None)."""


def check_world(world: str) -> None:
    if world not in WORLDS:
        raise ValueError(f"world={world!r} is not allowed; allowed: {list(WORLDS)}")


@dataclass(frozen=True)
class NavigationDomain:
    """A grid layout (D1-D4 or one of your own) as a :class:`Domain`.

    ``beliefs`` optionally gives her belief as a mapping or a yaml path, for a layout that ships
    none (``configs/belief/<name>.yaml`` is used otherwise).
    """

    layout: Layout
    failure_key: str = "pit"
    discrete_actions: bool = False
    human_reward_is_task_reward: bool = True
    unsupported: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def from_spec(cls, spec: str | Path | Mapping[str, Any] | Layout) -> NavigationDomain:
        """From a shipped name, a layout yaml, a mapping or a :class:`Layout` (LayoutError if bad)."""
        return cls(load_layout(spec))

    @property
    def name(self) -> str:
        return self.layout.name

    @property
    def horizon(self) -> int:
        return self.layout.horizon

    def check_available(self) -> None:
        return None  # the grid needs nothing beyond the package

    def believed_motion(self, belief: Any = None) -> MotionModel:
        """Her believed dynamics ``T_H`` (the shipped belief unless ``belief`` is given)."""
        from eps_torchrl.humans import make_human

        return make_human(self.layout, "default", belief=belief).belief

    def make_env(self, num_envs: int, seed: int, *, world: str = "agent", exploring_starts: float = 0.0,
                 device: str = "cpu", belief: Any = None) -> EnvBase:
        check_world(world)
        motion = self.believed_motion(belief) if world == "human" else None
        return make_navigation(self.layout, batch_size=num_envs, seed=seed, device=device, motion=motion,
                               exploring_starts=exploring_starts)

    def make_eval_env(self, num_envs: int, seed: int, *, world: str = "agent", device: str = "cpu",
                      belief: Any = None) -> EnvBase:
        return self.make_env(num_envs, seed, world=world, device=device, belief=belief)

    def make_learners(self, model: str, members: int) -> tuple[Any, Any]:
        """Positions in ``[0, size]``; ``T^_A`` is censored by the walls as the world is."""
        from eps_torchrl.modules import GaussianDynamics, SurrogateReward

        obs_range = (0.0, float(self.layout.size))
        dynamics = (GaussianDynamics(2, 2, obs_range=obs_range, walls=self.layout.wall_mask())
                    if model == "expectation" else None)
        return dynamics, SurrogateReward(2, 2, members=members, obs_range=obs_range)

    def human(self, kind: str, seed: int, belief: Any = None, **settings: Any) -> Any:
        from eps_torchrl.humans import make_human

        return make_human(self.layout, kind, seed=seed, belief=belief, **settings)

    labeler = human  # on a grid the synthetic human answers the queries herself

    def default_human(self, seed: int = 0) -> Any | None:
        from eps_torchrl.humans.synthetic import belief_dir

        if not (belief_dir() / f"{self.name}.yaml").is_file():
            return None
        return self.human("default", seed)

    def web_clips(self) -> tuple[bytes, Callable[[TensorDictBase], list[dict[str, Any]]]]:
        """The picture and the clip maker the browser labeler shows people."""
        from eps_torchrl.labelling import domain_png, navigation_clips

        return domain_png(self.layout), lambda pairs: navigation_clips(pairs, self.layout.size)

    def episode_measures(self, episodes: TensorDictBase) -> dict[str, float]:
        from eps_torchrl.evaluation.measures import pit_clearance
        from eps_torchrl.evaluation.rollouts import episode_paths

        if self.layout.pit is None:
            return {}
        return {"pit_clearance": pit_clearance(episode_paths(episodes), self.layout.pit)}

    def save_figures(self, run_dir: Path, episodes: TensorDictBase, title: str,
                     policy: TensorDictModuleBase, logger: Logger | None, step: int, seed: int) -> None:
        from eps_torchrl.evaluation.plots import save_paths_figure
        from eps_torchrl.evaluation.rollouts import episode_paths

        save_paths_figure(self.layout, episode_paths(episodes), Path(run_dir) / "paths.png", title=title)

    def save_believed_figures(self, run_dir: Path, episodes: TensorDictBase) -> None:
        from eps_torchrl.evaluation.plots import save_paths_figure
        from eps_torchrl.evaluation.rollouts import episode_paths

        save_paths_figure(self.layout, episode_paths(episodes), Path(run_dir) / "expected_paths.png",
                          title=f"Expected by her on {self.name.upper()}", colour="tab:purple")

    def evaluation_figure(self, episodes: TensorDictBase, title: str) -> Any:
        from eps_torchrl.evaluation.plots import paths_figure
        from eps_torchrl.evaluation.rollouts import episode_paths

        return paths_figure(self.layout, episode_paths(episodes), title=title)

    def pair_picture(self, first: torch.Tensor, second: torch.Tensor) -> Any:
        from eps_torchrl.evaluation.plots import pair_picture

        return pair_picture(self.layout, first, second)


def load_domain(spec: Mapping[str, Any] | str | Path | Layout) -> Domain:
    """The domain a config's ``domain`` mapping describes: ``kind: driving`` is the highway, anything
    else a navigation layout (a shipped name, a yaml path or a :class:`Layout` work too).

    Raises ``ValueError`` (a ``LayoutError`` for layouts) naming the first bad value.
    """
    if isinstance(spec, Mapping) and spec.get("kind", "navigation") == "driving":
        from eps_torchrl.envs.highway.domain import DrivingDomain

        return DrivingDomain.from_dict(spec)
    if isinstance(spec, Mapping):
        if spec.get("kind", "navigation") != "navigation":
            raise ValueError(f"domain.kind={spec['kind']!r} is not allowed; allowed: 'navigation', 'driving'")
        spec = {k: v for k, v in spec.items() if k != "kind"}
    return NavigationDomain.from_spec(spec)
