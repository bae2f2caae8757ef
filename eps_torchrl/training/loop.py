"""The parts of the off-policy loop a recipe writes out: a run's state, its evaluator and its log.

A recipe builds the TorchRL parts, puts them in a :class:`Run` and writes the loop itself::

    for batch in run.batches():                        # the collector, to the frame budget
        metrics = run.absorb(batch)                    # count the frames, store the batch
        metrics |= learner.step(batch, run.frames)     # EPS / DRLHP: query, label, refit
        metrics |= run.update(run.updates_due(batch))  # SAC updates on sampled batches
        run.record(metrics)                            # log; evaluate when due
        if run.checkpoint_due():
            run.save()

A checkpoint holds every piece of state, the collector's in-flight step and all random
generators included, so a resumed run continues exactly as if uninterrupted.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase
from torchrl.record.loggers import Logger
from tqdm.auto import tqdm

from eps_torchrl.evaluation.rollouts import episode_metrics, run_episodes
from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from eps_torchrl.training.collector_state import collector_state, restore_collector_state, storage_on_its_device
from eps_torchrl.training.loggers import wandb_run_id
from eps_torchrl.training.sac_update import METRIC_NAMES, SACUpdater
from eps_torchrl.training.stacked_sac import FusedSACUpdater
from eps_torchrl.utils.atomic import atomic_write
from eps_torchrl.utils.rng import untouched_rng

# Keys that say how a run computes, not what it trains: a checkpoint resumes under another value
# (the two SAC updaters are the same losses, and sac.bf16 and preferences.bf16 the same losses at
# another precision; checkpoints are the recipe's own either way).
RESUME_FREE = {"sac": ("updater", "bf16"), "preferences": ("bf16",)}


# A measure run at every evaluation: (the evaluation's episodes, frames so far) -> metrics
EvaluationHook = Callable[[TensorDictBase, int], dict[str, float]]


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


class Evaluator:
    """Deterministic episodes of a policy on fresh envs; keeps the learning curve.

    Args:
        make_env: ``(seed, episodes) -> env``, one batched env running all episodes at once.
        episodes: episodes per evaluation.
        seed: the envs' seed (every evaluation sees the same starts).
        failure_key: the episode's failure flag (``"pit"``, ``"crash"``).
    """

    def __init__(self, make_env: Callable[[int, int], EnvBase], episodes: int, seed: int,
                 failure_key: str = "pit") -> None:
        self.make_env, self.episodes, self.seed, self.failure_key = make_env, episodes, seed, failure_key
        self.history: list[dict[str, float]] = []

    def __call__(self, policy: TensorDictModuleBase, episodes: int | None = None,
                 seed: int | None = None) -> tuple[dict[str, float], TensorDictBase]:
        """The episodes' metrics (return, success, failure, length) and the episodes themselves."""
        env = self.make_env(self.seed if seed is None else seed, episodes or self.episodes)
        data = run_episodes(env, policy, env.horizon)
        return episode_metrics(data, self.failure_key), data

    def write_history(self, path: str | Path) -> Path:
        """Writes the learning curve atomically (a kill leaves the previous file whole)."""
        text = json.dumps(self.history, indent=1).encode()
        return atomic_write(path, lambda f: f.write(text))


class MetricLog:
    """Scalars to a TorchRL logger (or nowhere), with env frames as the step."""

    def __init__(self, logger: Logger | None) -> None:
        self.logger = logger

    def __call__(self, metrics: dict[str, float], step: int) -> None:
        if self.logger is None or not metrics:
            return
        # one call, so W&B writes one history row per iteration, not one per scalar
        self.logger.log_metrics({key: float(value) for key, value in metrics.items()}, step=step)


@dataclass
class Run:
    """One recipe run's parts and progress; its methods are the steps of the loop.

    Attributes:
        collector: a TorchRL ``Collector`` whose env offers ``rng_state`` / ``set_rng_state``.
        buffer: the replay buffer batches go into and SAC samples.
        updater: the SAC step (TorchRL's ``SACLoss`` + Adam, or the stacked step of one).
        policy: the acting policy (shares its parameters with the updater's actor).
        evaluator: evaluation episodes and the learning curve.
        settings: budget and schedule.
        run_dir: where the checkpoint and the learning curve go.
        log: where metrics go.
        preferences: the run's preference learner, checkpointed with it (``None`` for SAC).
        config: the resolved config, saved in the checkpoint and compared on resume.
        on_evaluation: hooks ``(episodes, frames) -> metrics`` run at every evaluation
            (``eps_torchrl.training.progress``): their metrics join the learning curve and the
            logger's ``eval/`` charts; they run under a copy of the random state.
    """

    collector: Collector
    buffer: ReplayBuffer
    updater: SACUpdater | FusedSACUpdater
    policy: TensorDictModuleBase
    evaluator: Evaluator
    settings: LoopSettings
    run_dir: Path
    log: MetricLog = field(default_factory=lambda: MetricLog(None))
    preferences: Any = None
    config: dict = field(default_factory=dict)
    on_evaluation: list[EvaluationHook] = field(default_factory=list)
    frames: int = 0
    updates: int = 0
    wall_seconds: float = 0.0

    def __post_init__(self) -> None:
        self.run_dir = Path(self.run_dir)
        self._next_eval = self.settings.eval_every
        self._next_ckpt = self.settings.checkpoint_every
        self._start = time.perf_counter()

    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / "checkpoints" / "last.pt"

    @property
    def history(self) -> list[dict[str, float]]:
        return self.evaluator.history

    @property
    def done(self) -> bool:
        return self.frames >= self.settings.frames

    # ------------------------------------------------------------------ the loop's steps
    def batches(self) -> Iterator[TensorDictBase]:
        """The collector's batches until the frame budget is reached (none if it already is);
        starts the run's clock, continuing a resumed run's."""
        self._start = time.perf_counter() - self.wall_seconds
        if not self.done:
            for batch in self.collector:
                yield batch
                if self.done:
                    break
        self.collector.shutdown()

    def absorb(self, batch: TensorDictBase) -> dict[str, float]:
        """Counts the batch's frames and stores it; returns its finished episodes' statistics."""
        self.frames += batch.numel()
        self.buffer.extend(batch)
        return episode_stats(batch, self.evaluator.failure_key)

    def updates_due(self, batch: TensorDictBase) -> int:
        """SAC updates after this batch (none before ``init_random_frames`` or a full batch)."""
        s = self.settings
        if self.frames < s.init_random_frames or len(self.buffer) < self.buffer.batch_size:
            return 0
        return max(round(batch.numel() * s.updates_per_frame), 0)

    def update(self, n: int) -> dict[str, float]:
        """``n`` SAC updates on batches sampled from the buffer; the mean of their metrics."""
        if n <= 0:
            return {}
        total: torch.Tensor | float = 0.0  # becomes a tensor on the updater's device
        if getattr(self.updater, "presample", False):  # the stacked step: one buffer call
            for batch in sample_batches(self.buffer, n):
                total = total + self.updater(batch)
        else:
            for _ in range(n):
                total = total + self.updater(self.buffer.sample())
        if hasattr(self.updater, "sync"):  # the acting policy follows the update
            self.updater.sync()
        self.updates += n
        return update_metrics(total / n)

    def record(self, metrics: dict[str, float], wall_seconds: float | None = None) -> None:
        """Logs an iteration's metrics and evaluates when due (``wall_seconds``: the clock's, else
        the time since :meth:`batches` started)."""
        self.wall_seconds = time.perf_counter() - self._start if wall_seconds is None else wall_seconds
        metrics["fps"] = self.frames / max(self.wall_seconds, 1e-9)
        self.log(metrics, self.frames)
        if self.frames >= self._next_eval or self.done:
            self.evaluate_and_record()
            self._next_eval += self.settings.eval_every

    def checkpoint_due(self) -> bool:
        """True when a checkpoint is due now (advances the schedule)."""
        if self.frames >= self._next_ckpt or self.done:
            self._next_ckpt += self.settings.checkpoint_every
            return True
        return False

    def progress_bar(self, desc: str = "frames") -> tqdm:
        return tqdm(total=self.settings.frames, initial=self.frames, desc=desc, unit="f",
                    dynamic_ncols=True, mininterval=2.0)

    def show(self, bar: tqdm, batch: TensorDictBase) -> None:
        """Advances the progress bar by the batch, with the last evaluation's return."""
        bar.update(batch.numel())
        bar.set_postfix(ret=f"{self.history[-1]['return_mean']:.1f}" if self.history else "-", upd=self.updates)

    def evaluate(self, episodes: int | None = None, seed: int | None = None) -> tuple[dict, TensorDictBase]:
        """Deterministic episodes of the current policy; metrics and episodes."""
        return self.evaluator(self.policy, episodes, seed)

    def evaluate_and_record(self) -> dict[str, float]:
        """Evaluates, runs the ``on_evaluation`` hooks, appends the learning curve's row and logs it."""
        metrics, episodes = self.evaluate()
        with untouched_rng():  # measuring must not move the generators training draws from
            for hook in self.on_evaluation:
                metrics.update(hook(episodes, self.frames))
        row = {"frames": self.frames, "updates": self.updates,
               "wall_seconds": round(self.wall_seconds, 2), **metrics}
        self.history.append(row)
        self.log({f"eval/{k}": v for k, v in metrics.items() if v is not None}, self.frames)
        return row

    def write_history(self, path: str | Path | None = None) -> Path:
        return self.evaluator.write_history(path or self.run_dir / "learning_curve.json")

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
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
            **collector_state(self.collector),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else None,
            "preferences": self.preferences.state_dict() if self.preferences is not None else None,
            "logger_id": wandb_run_id(self.log.logger),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.frames, self.updates = state["frames"], state["updates"]
        self.wall_seconds = state["wall_seconds"]
        self.evaluator.history[:] = list(state["history"])
        self._next_eval, self._next_ckpt = state["next_eval"], state["next_ckpt"]
        self.updater.load_state_dict(state["updater"])
        self.buffer.load_state_dict(state["buffer"])
        storage_on_its_device(self.buffer.storage)
        restore_collector_state(self.collector, state)
        restore_rng_states(state)
        if self.preferences is not None:
            self.preferences.load_state_dict(state["preferences"])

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


def episode_stats(batch: TensorDictBase, failure_key: str) -> dict[str, float]:
    """Success and failure rates of the episodes that end in ``batch`` (nothing if none does)."""
    done = batch["next", "done"].squeeze(-1)
    if not done.any():
        return {}
    return {
        "train/episode_success": batch["next", "success"].squeeze(-1)[done].float().mean().item(),
        f"train/episode_{failure_key}": batch["next", failure_key].squeeze(-1)[done].float().mean().item(),
    }


def sample_batches(buffer: ReplayBuffer, n: int) -> tuple[TensorDictBase, ...]:
    """``n`` batches of the buffer's batch size from one ``sample`` call (uniform with replacement,
    as ``n`` calls are, but one random stream; its reward transform runs once on all of them)."""
    with warnings.catch_warnings():  # asking for n batch sizes at once is the point here
        warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")
        return buffer.sample(n * buffer.batch_size).split(buffer.batch_size)


def restore_rng_states(state: dict[str, Any]) -> None:
    """Torch's CPU generator, and the CUDA ones where the checkpoint has them and CUDA is here."""
    torch.set_rng_state(state["torch_rng"])
    if state.get("cuda_rng") is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda_rng"])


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
