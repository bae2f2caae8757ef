"""The off-policy training loop every recipe drives: collect, store, (hooks), update, evaluate.

Hooks are where a recipe adds its own steps between collection and the policy update (EPS
fits dynamics and the surrogate reward there); a hook's ``state_dict`` goes into the
checkpoint. Resuming restores every piece of state, the collector's in-flight episode and
all random generators included, so a resumed run continues exactly as if uninterrupted.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer
from torchrl.record.loggers import Logger
from tqdm.auto import tqdm

from eps_torchrl.envs.navigation import NavigationEnv
from eps_torchrl.evaluation.rollouts import episode_metrics, run_episodes
from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from eps_torchrl.training.loggers import wandb_run_id
from eps_torchrl.training.sac_update import METRIC_NAMES, SACUpdater
from eps_torchrl.training.stacked_sac import LoneStackedUpdater

# Keys that say how a run computes, not what it trains: a checkpoint resumes under another value
# (the two SAC updaters are the same losses, and sac.bf16 and preferences.bf16 the same losses at
# another precision; checkpoints are the recipe's own either way).
RESUME_FREE = {"sac": ("updater", "bf16"), "preferences": ("bf16",)}


class Hook(Protocol):
    """A recipe step run on every collected batch before the updates; returns metrics."""

    def __call__(self, trainer: OffPolicyTrainer, batch: TensorDictBase) -> dict[str, float]: ...


@dataclass
class LoopSettings:
    """Budget and schedule of one run (all counts in env frames)."""

    frames: int
    frames_per_batch: int
    init_random_frames: int
    updates_per_frame: float
    eval_every: int
    eval_episodes: int
    checkpoint_every: int
    eval_seed: int = 12345


class OffPolicyTrainer:
    """Runs collection and SAC updates to a frame budget, with eval, logging and checkpoints.

    Args:
        collector: TorchRL collector over a :class:`NavigationEnv` (or any env with
            ``rng_state``/``set_rng_state`` for exact resume).
        buffer: replay buffer the batches are extended into and sampled from.
        updater: the SAC update (``sac.updater``: TorchRL's SACLoss or the stacked step of one).
        policy: the acting policy (shares parameters with the updater's actor).
        eval_env_fn: ``(seed, episodes) -> env``, a fresh batched env for evaluation episodes.
        settings: budget and schedule.
        run_dir: where checkpoints and the learning curve go.
        logger: a TorchRL logger, or ``None``.
        hooks: recipe steps run on each batch before the updates.
    """

    def __init__(
        self,
        collector: Collector,
        buffer: ReplayBuffer,
        updater: SACUpdater | LoneStackedUpdater,
        policy: TensorDictModuleBase,
        eval_env_fn: Callable[[int, int], NavigationEnv],
        settings: LoopSettings,
        run_dir: str | Path,
        logger: Logger | None = None,
        hooks: Sequence[Hook] = (),
        config: dict | None = None,
    ) -> None:
        self.collector, self.buffer, self.updater, self.policy = collector, buffer, updater, policy
        self.eval_env_fn, self.settings, self.logger = eval_env_fn, settings, logger
        self.run_dir = Path(run_dir)
        self.hooks = list(hooks)
        self.config = config or {}
        self.frames = 0
        self.updates = 0
        self.wall_seconds = 0.0
        self.history: list[dict[str, float]] = []
        self._next_eval = settings.eval_every
        self._next_ckpt = settings.checkpoint_every
        self.failure_key = getattr(collector.env, "FAILURE_KEY", "pit")

    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / "checkpoints" / "last.pt"

    # ------------------------------------------------------------------ main loop
    def train(self) -> list[dict[str, float]]:
        """Trains to ``settings.frames``; returns the evaluation history (learning curve)."""
        bar = self._progress_bar()
        start = time.perf_counter() - self.wall_seconds
        for batch in self.collector if not self.done else ():
            metrics = self.absorb(batch)
            metrics.update(self._update(self.updates_due(batch)))
            self.wall_seconds = time.perf_counter() - start
            self.record(metrics)
            if self.checkpoint_due():
                self.save()
            bar.update(batch.numel())
            bar.set_postfix(ret=f"{self.history[-1]['return_mean']:.1f}" if self.history else "-",
                            upd=self.updates)
            if self.done:
                break
        bar.close()
        self.collector.shutdown()
        return self.history

    # The steps of one iteration, public so that a group of trainers can run them in lockstep
    # with one stacked update (``eps_torchrl.training.group``).
    @property
    def done(self) -> bool:
        return self.frames >= self.settings.frames

    def absorb(self, batch: TensorDictBase) -> dict[str, float]:
        """Counts, stores and runs the hooks on a collected batch; returns their metrics."""
        self.frames += batch.numel()
        self.buffer.extend(batch)
        metrics = self._episode_stats(batch)
        for hook in self.hooks:
            metrics.update(hook(self, batch))
        return metrics

    def updates_due(self, batch: TensorDictBase) -> int:
        """How many SAC updates follow this batch (none before ``init_random_frames`` or a full batch)."""
        s = self.settings
        if self.frames < s.init_random_frames or len(self.buffer) < self.buffer.batch_size:
            return 0
        return max(round(batch.numel() * s.updates_per_frame), 0)

    def record(self, metrics: dict[str, float]) -> None:
        """Logs an iteration's metrics and evaluates when due (``wall_seconds`` already set)."""
        metrics["fps"] = self.frames / max(self.wall_seconds, 1e-9)
        self._log(metrics)
        if self.frames >= self._next_eval or self.done:
            self.evaluate_and_record()
            self._next_eval += self.settings.eval_every

    def checkpoint_due(self) -> bool:
        """True when a checkpoint is due now (advances the schedule)."""
        if self.frames >= self._next_ckpt or self.done:
            self._next_ckpt += self.settings.checkpoint_every
            return True
        return False

    def _progress_bar(self) -> tqdm:
        return tqdm(total=self.settings.frames, initial=self.frames, desc="frames", unit="f",
                    dynamic_ncols=True, mininterval=2.0)

    def _update(self, n: int) -> dict[str, float]:
        if n <= 0:
            return {}
        total = torch.zeros(len(METRIC_NAMES))
        if getattr(self.updater, "presample", False):  # sac.updater=stacked: one buffer call
            for batch in sample_batches(self.buffer, n):
                total += self.updater(batch)
        else:
            for _ in range(n):
                total += self.updater(self.buffer.sample())
        if hasattr(self.updater, "sync"):  # the acting policy follows the update
            self.updater.sync()
        self.updates += n
        return update_metrics(total / n)

    def _episode_stats(self, batch: TensorDictBase) -> dict[str, float]:
        done = batch["next", "done"].squeeze(-1)
        if not done.any():
            return {}
        return {
            "train/episode_success": batch["next", "success"].squeeze(-1)[done].float().mean().item(),
            f"train/episode_{self.failure_key}":
                batch["next", self.failure_key].squeeze(-1)[done].float().mean().item(),
        }

    def evaluate(self, episodes: int | None = None, seed: int | None = None) -> tuple[dict, TensorDictBase]:
        """Deterministic episodes of the current policy on a fresh env; metrics and episodes."""
        s = self.settings
        env = self.eval_env_fn(s.eval_seed if seed is None else seed, episodes or s.eval_episodes)
        data = run_episodes(env, self.policy, env.horizon)
        return episode_metrics(data, self.failure_key), data

    def evaluate_and_record(self) -> dict[str, float]:
        metrics, _ = self.evaluate()
        row = {"frames": self.frames, "updates": self.updates,
               "wall_seconds": round(self.wall_seconds, 2), **metrics}
        self.history.append(row)
        self._log({f"eval/{k}": v for k, v in metrics.items()})
        return row

    def _log(self, metrics: dict[str, float]) -> None:
        if self.logger is None:
            return
        for key, value in metrics.items():
            self.logger.log_scalar(key, float(value), step=self.frames)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        c = self.collector
        return {
            "frames": self.frames,
            "updates": self.updates,
            "wall_seconds": self.wall_seconds,
            "history": self.history,
            "next_eval": self._next_eval,
            "next_ckpt": self._next_ckpt,
            "settings": asdict(self.settings),
            "config": self.config,
            "updater": self.updater.state_dict(),
            "buffer": self.buffer.state_dict(),
            "collector": c.state_dict(),
            # TorchRL collectors do not serialise the in-flight env step ("runtime env state
            # is not generally serializable"), so the carrier and env RNG are saved here.
            "carrier": c._carrier.clone(),
            "traj_pool": c._traj_pool.state_dict(),
            "env_rng": c.env.rng_state(),
            "torch_rng": torch.get_rng_state(),
            "hooks": {str(i): h.state_dict() for i, h in enumerate(self.hooks)
                      if hasattr(h, "state_dict")},
            "logger_id": wandb_run_id(self.logger),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.frames, self.updates = state["frames"], state["updates"]
        self.wall_seconds, self.history = state["wall_seconds"], list(state["history"])
        self._next_eval, self._next_ckpt = state["next_eval"], state["next_ckpt"]
        self.updater.load_state_dict(state["updater"])
        self.buffer.load_state_dict(state["buffer"])
        c = self.collector
        c.load_state_dict(state["collector"], strict=False)  # env buffers are layout constants
        c._carrier = state["carrier"].clone()
        c._traj_pool.load_state_dict(state["traj_pool"])
        c.env.set_rng_state(state["env_rng"])
        torch.set_rng_state(state["torch_rng"])
        for i, h in enumerate(self.hooks):
            if str(i) in state["hooks"]:
                h.load_state_dict(state["hooks"][str(i)])

    def save(self, path: str | Path | None = None) -> Path:
        """Atomically writes the full state (default ``run_dir/checkpoints/last.pt``)."""
        return save_checkpoint(self.state_dict(), path or self.checkpoint_path)

    def resume(self, checkpoint: str | Path | dict, must_match: Sequence[str] = ()) -> None:
        """Loads a checkpoint (path or loaded dict); ``must_match`` config keys must equal this run's."""
        state = checkpoint if isinstance(checkpoint, dict) else load_checkpoint(checkpoint)
        path = state.get("path", checkpoint if not isinstance(checkpoint, dict) else "<checkpoint>")
        try:
            saved = state["config"]
            for key in must_match:  # dotted keys reach inside groups: "human.kind"
                ours = _lookup(self.config, key, drop=RESUME_FREE)
                theirs = _lookup(saved, key, drop=RESUME_FREE)
                if theirs != ours:
                    raise CheckpointError(
                        f"resume={str(path)!r}: checkpoint has {key}={theirs!r} but this "
                        f"run has {key}={ours!r}"
                    )
            self.load_state_dict(state)
        except KeyError as err:
            raise CheckpointError(f"resume={str(path)!r}: checkpoint lacks {err}") from err

    def write_history(self, path: str | Path | None = None) -> Path:
        path = Path(path or self.run_dir / "learning_curve.json")
        path.write_text(json.dumps(self.history, indent=1))
        return path


def sample_batches(buffer: ReplayBuffer, n: int) -> tuple[TensorDictBase, ...]:
    """``n`` batches of the buffer's batch size from one ``sample`` call (uniform with replacement,
    as ``n`` calls are, but one random stream; its reward transform runs once on all of them)."""
    with warnings.catch_warnings():  # asking for n batch sizes at once is the point here
        warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")
        return buffer.sample(n * buffer.batch_size).split(buffer.batch_size)


def update_metrics(mean: torch.Tensor) -> dict[str, float]:
    """The logged names of one member's mean SAC metrics (in ``METRIC_NAMES`` order)."""
    return {f"train/{k}": v for k, v in zip(METRIC_NAMES, mean.tolist(), strict=True)}


def _lookup(config: dict, dotted: str, drop: dict[str, tuple[str, ...]] | None = None) -> Any:
    value: Any = config
    for part in dotted.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    if drop and dotted in drop and isinstance(value, dict):
        value = {k: v for k, v in value.items() if k not in drop[dotted]}
    return value
