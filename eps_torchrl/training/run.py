"""What every recipe does around its training loop: set-up, TorchRL parts, and the outputs.

A run directory holds ``eval.json``, ``paths.png`` (driving: ``drive.gif``, one test drive),
``eval_trajectories.pt``, ``learning_curve.json``, ``checkpoints/last.pt`` and the logger's files.
"""

from __future__ import annotations

import json
import random
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, OneHot, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.record.loggers import Logger

from eps_torchrl.envs.domains import make_navigation
from eps_torchrl.envs.highway.domain import DrivingDomain
from eps_torchrl.envs.layout import Layout, LayoutError
from eps_torchrl.envs.motion import MotionModel
from eps_torchrl.evaluation.measures import pit_clearance
from eps_torchrl.evaluation.plots import save_paths_figure
from eps_torchrl.evaluation.rollouts import episode_metrics, episode_paths, load_trajectories, run_episodes
from eps_torchrl.humans import make_human
from eps_torchrl.modules.ranges import observation_range
from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint
from eps_torchrl.training.config import ConfigError, resolved_updater, validate
from eps_torchrl.training.loggers import make_logger
from eps_torchrl.training.loop import LoopSettings, OffPolicyTrainer
from eps_torchrl.training.sac_update import SACUpdater, make_discrete_sac_loss, make_sac_loss
from eps_torchrl.training.stacked_sac import LoneStackedUpdater
from eps_torchrl.utils.atomic import atomic_write
from eps_torchrl.utils.cpu import resolve_bf16, usable_cores, warn_if_bf16_is_slow
from eps_torchrl.utils.heap import keep_freed_memory, peak_resident_mb


@dataclass
class RunSetup:
    """What :func:`prepare_run` established before any training."""

    layout: Layout | DrivingDomain  # a navigation layout or the driving domain
    run_dir: Path
    logger: Logger | None
    checkpoint: dict | None
    config: dict


@dataclass
class BuiltRun:
    """A recipe run built and ready to train: its trainer, what a resume must match, how it ends.

    ``run()`` is what a recipe does alone; a stacked group (``eps_torchrl.training.group``)
    builds several, trains them in lockstep and then calls each one's ``close`` and ``finish``.
    """

    trainer: OffPolicyTrainer
    setup: RunSetup
    must_match: tuple[str, ...]
    finish: Callable[[], dict[str, Any]]  # final evaluation and outputs; returns eval.json
    close: Callable[[], None] = lambda: None  # stops what the run started (a labelling service)

    def resume_if_asked(self) -> None:
        """Restores the checkpoint the config's ``resume=`` names, checking ``must_match``."""
        if self.setup.checkpoint is not None:
            self.trainer.resume(self.setup.checkpoint, must_match=self.must_match)

    def run(self) -> dict[str, Any]:
        """Resumes if asked, trains to the budget, closes and writes the outputs."""
        try:
            self.resume_if_asked()
            self.trainer.train()
        finally:
            self.close()
        return self.finish()


def seed_everything(seed: int) -> None:
    """Seeds torch, numpy and random (the envs have their own generators)."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def prepare_run(cfg: DictConfig) -> RunSetup:
    """Validates the config, loads the checkpoint to resume (if any), seeds, makes the logger."""
    layout = validate(cfg)
    checkpoint = load_checkpoint(cfg.resume) if cfg.resume else None
    torch.set_num_threads(cfg.threads or usable_cores())
    if cfg.keep_freed_memory:
        keep_freed_memory()
    seed_everything(cfg.seed)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    config = OmegaConf.to_container(cfg, resolve=True)
    logger = make_logger(
        cfg.logger.backend, run_dir, exp_name=f"{cfg.method}-{layout.name}-seed{cfg.seed}",
        project=cfg.logger.project, mode=cfg.logger.mode, config=config,
        run_id=checkpoint.get("logger_id") if checkpoint else None,
    )
    return RunSetup(layout=layout, run_dir=run_dir, logger=logger, checkpoint=checkpoint,
                    config=config)


def believed_motion(layout: Layout) -> MotionModel:
    """The domain's default human's belief ``T_H`` (``configs/belief/<domain>.yaml``)."""
    return make_human(layout, "default").belief


def make_training_env(cfg: DictConfig, layout: Layout | DrivingDomain) -> EnvBase:
    """The batched env the collector steps (exploring starts; her believed dynamics if ``world=human``).

    Driving: the domain's training road, or the dry road her belief holds if ``world=human``.
    """
    if isinstance(layout, DrivingDomain):
        road = "dry" if cfg.world == "human" else layout.train_road
        return layout.make_env(road, num_envs=cfg.collect.num_envs, seed=cfg.seed)
    motion = believed_motion(layout) if cfg.world == "human" else None
    return make_navigation(layout, batch_size=cfg.collect.num_envs, seed=cfg.seed, device=cfg.device,
                           motion=motion, exploring_starts=cfg.collect.exploring_starts)


def eval_env_factory(cfg: DictConfig, layout: Layout | DrivingDomain) -> Callable[[int, int], EnvBase]:
    """``(seed, episodes) -> env`` for deterministic evaluation from the start cell (driving: its
    evaluation road)."""
    if isinstance(layout, DrivingDomain):
        return lambda seed, n: layout.make_env(layout.eval_road, num_envs=n, seed=seed)
    return lambda seed, n: make_navigation(layout, batch_size=n, seed=seed, device=cfg.device)


def make_sac(cfg: DictConfig, env: EnvBase) -> SACUpdater | LoneStackedUpdater:
    """SACLoss (DiscreteSACLoss for one-hot actions) and its updater from ``cfg.sac`` (the acting
    policy is ``.loss.actor_network``); ``sac.updater`` picks TorchRL's step or the stacked one."""
    if isinstance(env.action_spec_unbatched, OneHot):
        loss = make_discrete_sac_loss(
            obs_dim=env.observation_spec["observation"].shape[-1], action_spec=env.action_spec_unbatched,
            hidden=tuple(cfg.sac.hidden), gamma=cfg.sac.gamma, alpha_init=cfg.sac.alpha_init,
            target_entropy=cfg.sac.target_entropy, target_entropy_weight=cfg.sac.target_entropy_weight,
            device=cfg.device)
        return SACUpdater(loss, lr=cfg.sac.lr, tau=cfg.sac.tau, compile=cfg.sac.compile)
    loss = make_sac_loss(
        obs_dim=env.observation_spec["observation"].shape[-1],
        action_spec=env.action_spec_unbatched, hidden=tuple(cfg.sac.hidden), gamma=cfg.sac.gamma,
        alpha_init=cfg.sac.alpha_init, target_entropy=cfg.sac.target_entropy,
        obs_range=observation_range(env), device=cfg.device,
    )
    updater = SACUpdater(loss, lr=cfg.sac.lr, tau=cfg.sac.tau, compile=cfg.sac.compile)
    if resolved_updater(cfg) != "stacked":
        return updater
    bf16 = resolve_bf16(cfg.sac.bf16)
    warn_if_bf16_is_slow(bf16)
    return LoneStackedUpdater(updater, bf16=bf16)


def make_collector(env: EnvBase, policy: TensorDictModuleBase, cfg: DictConfig) -> Collector:
    """A single-process collector in batches over the batched env; the trainer stops it at ``cfg.frames``.

    Unbounded (``total_frames=-1``) because a bounded collector closes its env as it hands out
    the last batch, before the trainer's final checkpoint: a stateful env (the driving
    scenes) would lose the state that checkpoint must hold.
    """
    return Collector(
        env, policy, frames_per_batch=cfg.collect.frames_per_batch, total_frames=-1,
        init_random_frames=cfg.collect.init_random_frames, device=cfg.device,
        auto_register_policy_transforms=False,
    )


def make_replay_buffer(cfg: DictConfig, transform=None) -> TensorDictReplayBuffer:
    """Uniform replay over ``[time, env]`` storage (``ndim=2`` keeps trajectories sliceable)."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.sac.buffer_size, ndim=2, device=cfg.device),
        batch_size=cfg.sac.batch_size, transform=transform, prefetch=None,
    )


def loop_settings(cfg: DictConfig) -> LoopSettings:
    return LoopSettings(
        frames=cfg.frames, frames_per_batch=cfg.collect.frames_per_batch,
        init_random_frames=cfg.collect.init_random_frames,
        updates_per_frame=cfg.sac.updates_per_frame, eval_every=cfg.eval.every,
        eval_episodes=cfg.eval.episodes, checkpoint_every=cfg.checkpoint_every,
        eval_seed=cfg.eval.seed,
    )


def finish_run(
    trainer: OffPolicyTrainer, setup: RunSetup, cfg: DictConfig, extra: dict[str, Any] | None = None,
    measure: Callable[[TensorDictBase], dict[str, float]] | None = None,
) -> dict[str, Any]:
    """Final deterministic evaluation; writes eval.json, paths.png, eval_trajectories.pt.

    ``measure(episodes)`` adds method-specific measures of the evaluation episodes.
    """
    metrics, episodes = trainer.evaluate()
    trainer.write_history()
    if isinstance(setup.layout, DrivingDomain):  # a clip of one test drive, and the W&B video panel
        from eps_torchrl.evaluation.driving import log_video, record_drive, save_gif

        frames = record_drive(trainer.policy, setup.layout, setup.layout.eval_road, seed=cfg.eval.seed)
        gif = save_gif(frames, setup.run_dir / "drive.gif")
        log_video(setup.logger, "eval/drive", gif, step=trainer.frames)
    counts = {"frames": trainer.frames, "updates": trainer.updates,
              "wall_seconds": round(trainer.wall_seconds, 2), "threads": torch.get_num_threads(),
              "sac_updater": resolved_updater(cfg),
              "sac_bf16": isinstance(trainer.updater, LoneStackedUpdater) and trainer.updater.bf16}
    return write_results(setup, cfg, metrics, episodes, {**counts, **(extra or {})}, measure)


def believed_world_results(trainer: OffPolicyTrainer, cfg: DictConfig, layout: Layout | DrivingDomain,
                           run_dir: Path) -> dict[str, Any]:
    """The policy in the human's believed world (what she expects to see), for ``world=human``.

    Writes ``expected_trajectories.pt`` and ``expected_paths.png`` (driving: the dry road, no
    figure); returns the metrics there.
    """
    if isinstance(layout, DrivingDomain):
        env = layout.make_env("dry", num_envs=cfg.eval.episodes, seed=cfg.eval.seed)
        episodes = run_episodes(env, trainer.policy, layout.horizon)
        save_eval_trajectories(episodes, run_dir / "expected_trajectories.pt")
        return {"world": cfg.world, "believed_world": episode_metrics(episodes, env.FAILURE_KEY)}
    env = make_navigation(layout, batch_size=cfg.eval.episodes, seed=cfg.eval.seed, device=cfg.device,
                          motion=believed_motion(layout))
    episodes = run_episodes(env, trainer.policy, layout.horizon)
    metrics = episode_metrics(episodes)
    save_eval_trajectories(episodes, run_dir / "expected_trajectories.pt")
    save_paths_figure(layout, episode_paths(episodes), run_dir / "expected_paths.png",
                      title=f"Expected by her on {layout.name.upper()}", colour="tab:purple")
    return {"world": cfg.world, "believed_world": metrics}


def write_results(
    setup: RunSetup, cfg: DictConfig, metrics: dict[str, float], episodes: TensorDictBase,
    extra: dict[str, Any], measure: Callable[[TensorDictBase], dict[str, float]] | None = None,
) -> dict[str, Any]:
    """Writes a run's eval.json, eval_trajectories.pt and paths.png from its evaluation episodes.

    ``peak_rss_mb`` in eval.json is this process's peak resident memory when it is written.
    """
    metrics = dict(metrics)
    paths = episode_paths(episodes) if isinstance(setup.layout, Layout) else None  # driving: no map
    if paths is not None and setup.layout.pit is not None:
        metrics["pit_clearance"] = pit_clearance(paths, setup.layout.pit)
    if measure is not None:
        metrics.update(measure(episodes))
    counts = {k: extra[k] for k in ("frames", "updates", "wall_seconds") if k in extra}
    # The process's peak so far: a grid task's (one run or one stacked group per process), and
    # since its last start when it resumed.
    counts["peak_rss_mb"] = peak_resident_mb()
    result: dict[str, Any] = {  # counts first, then measures, then the method's own keys
        "method": cfg.method, "domain": setup.layout.name, "seed": cfg.seed,
        **counts, **metrics, **{k: v for k, v in extra.items() if k not in counts},
    }
    run_dir = setup.run_dir
    text = (json.dumps(result, indent=2) + "\n").encode()
    atomic_write(run_dir / "eval.json", lambda f: f.write(text))
    save_eval_trajectories(episodes, run_dir / "eval_trajectories.pt")
    title = (f"{cfg.method.upper()} on {setup.layout.name.upper()}: success "
             f"{metrics['success_rate']:.0%}, return {metrics['return_mean']:.1f}")
    if paths is not None:  # driving runs draw no map (their clips: benchmarks/highway_table1.py)
        save_paths_figure(setup.layout, paths, run_dir / "paths.png", title=title)
    if setup.logger is not None:
        step = int(result.get("frames", 0))
        for key in ("return_mean", "success_rate", "failure_rate"):
            setup.logger.log_scalar(f"final/{key}", float(metrics[key]), step=step)
        experiment = getattr(setup.logger, "experiment", None)
        if hasattr(experiment, "finish"):
            experiment.finish()
    return result


def run_cli(train: Callable[[DictConfig], dict[str, Any]], cfg: DictConfig,
            summary: Callable[[dict[str, Any]], str]) -> None:
    """A recipe's entry point: train, print a one-line summary; a bad input prints
    ``error: ...`` (one line naming the value and what is allowed) and exits with status 2."""
    try:
        result = train(cfg)
    except (ConfigError, LayoutError, CheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(f"{summary(result)} ({result['wall_seconds']:.0f} s) -> {cfg.run_dir}")


def save_eval_trajectories(episodes: TensorDictBase, path: Path) -> None:
    """Saves the evaluation episodes as a TensorDict (load with :func:`load_eval_trajectories`)."""
    episodes = episodes.detach().cpu()
    atomic_write(path, lambda f: torch.save(episodes, f))


def load_eval_trajectories(path: str | Path) -> TensorDictBase:
    """Reads ``eval_trajectories.pt`` back as a TensorDict ``[episodes, horizon]``."""
    return load_trajectories(path)


__all__ = [
    "BuiltRun", "OffPolicyTrainer", "RunSetup", "eval_env_factory", "finish_run", "load_eval_trajectories",
    "loop_settings", "make_collector", "make_replay_buffer", "make_sac", "make_training_env",
    "prepare_run", "run_cli", "seed_everything",
]
