"""What every recipe does around its loop: read the config, set up, and write the outputs.

This is the only training module that reads a hydra config; it hands plain values to the
factories (``eps_torchrl.training.factories``) and the parts. A run directory holds
``eval.json``, ``paths.png`` (driving: ``drive.gif``, one test drive), ``eval_trajectories.pt``,
``learning_curve.json`` and its picture ``learning_curves.png``, ``checkpoints/last.pt`` and the
logger's files. ``eval.json`` is
written last, so a folder holding it is a finished run.
"""

from __future__ import annotations

import json
import random
import sys
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.record.loggers import Logger

from eps_torchrl.envs.domain import Domain
from eps_torchrl.envs.layout import LayoutError
from eps_torchrl.evaluation.plots import save_learning_curves
from eps_torchrl.evaluation.rollouts import episode_metrics, load_trajectories, run_episodes
from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint
from eps_torchrl.training.config import ConfigError, resolved_updater, validate
from eps_torchrl.training.loggers import finish_logger, make_logger, run_identity
from eps_torchrl.training.loop import Evaluator, LoopSettings, Run
from eps_torchrl.training.media import log_final_figures
from eps_torchrl.training.run_folder import claim_run_dir, write_config
from eps_torchrl.training.stacked_sac import FusedSACUpdater
from eps_torchrl.utils.atomic import AtomicWriteError, atomic_write
from eps_torchrl.utils.cpu import resolve_bf16, usable_cores
from eps_torchrl.utils.heap import keep_freed_memory, peak_resident_mb


@dataclass
class RunSetup:
    """What :func:`prepare_run` established before any training."""

    domain: Domain
    run_dir: Path
    logger: Logger | None
    checkpoint: dict | None
    config: dict


@dataclass
class BuiltRun:
    """A recipe run built and not yet trained: its parts, what a resume must match, how it ends.

    A recipe's ``train`` runs the loop over ``run``; a stacked group
    (``eps_torchrl.training.group``) builds several, trains them in lockstep and then calls each
    one's ``close`` and ``finish``.
    """

    run: Run
    setup: RunSetup
    must_match: tuple[str, ...]
    finish: Callable[[], dict[str, Any]]  # final evaluation and outputs; returns eval.json
    close: Callable[[], None] = lambda: None  # stops what the run started (a labelling service)

    def resume_if_asked(self) -> None:
        """Restores the checkpoint the config's ``resume=`` names, checking ``must_match``."""
        if self.setup.checkpoint is not None:
            self.run.resume(self.setup.checkpoint, must_match=self.must_match)

    def train_and_finish(self, train: Callable[[Run], None]) -> dict[str, Any]:
        """Resumes if asked, runs the recipe's loop ``train`` over ``run``, closes what the run
        started (even if the loop fails), writes the outputs; returns eval.json's content."""
        try:
            self.resume_if_asked()
            train(self.run)
        except BaseException:
            finish_logger(self.setup.logger, exit_code=1)  # a refused resume or a failure: close its W&B run
            raise
        finally:
            self.close()
        return self.finish()


def seed_everything(seed: int) -> None:
    """Seeds torch, numpy and random (the envs have their own generators)."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def prepare_run(cfg: DictConfig, schema: type | None = None) -> RunSetup:
    """Validates the config against the recipe's ``schema``, loads the checkpoint to resume (if
    any), claims the run folder (``run_folder.claim_run_dir``) and writes the resolved config
    there as ``config.yaml``, seeds, makes the logger."""
    domain = validate(cfg, schema)
    checkpoint = load_checkpoint(cfg.resume) if cfg.resume else None
    # nothing is written before here: a refused config or checkpoint leaves the folder as it was
    run_dir = claim_run_dir(cfg.run_dir, resume=cfg.resume if checkpoint is not None else None,
                            overwrite=cfg.overwrite, logger_backend=cfg.logger.backend)
    config = OmegaConf.to_container(cfg, resolve=True)
    write_config(run_dir, config)
    torch.set_num_threads(cfg.threads or usable_cores())
    if cfg.keep_freed_memory:
        keep_freed_memory()
    seed_everything(cfg.seed)
    identity = run_identity(config, domain.name, default_group=sweep_group(domain.name))
    logger = make_logger(
        cfg.logger.backend, run_dir, exp_name=identity["name"],
        project=cfg.logger.project, mode=cfg.logger.mode, config=identity["config"],
        run_id=checkpoint.get("logger_id") if checkpoint else None, group=identity["group"],
        job_type=identity["job_type"], tags=identity["tags"],
    )
    return RunSetup(domain=domain, run_dir=run_dir, logger=logger, checkpoint=checkpoint, config=config)


# cfg.sac's keys that size the buffer and the schedule, not the update
NOT_UPDATER_KEYS = ("batch_size", "buffer_size", "updates_per_frame")


def sac_settings(cfg: DictConfig) -> dict[str, Any]:
    """``cfg.sac`` as the plain arguments of ``make_sac_updater`` (``auto`` choices resolved)."""
    sac = OmegaConf.to_container(cfg.sac, resolve=True)
    settings = {k: v for k, v in sac.items() if k not in NOT_UPDATER_KEYS}
    settings.update(updater=resolved_updater(cfg), bf16=resolve_bf16(cfg.sac.bf16), device=cfg.device,
                    hidden=tuple(cfg.sac.hidden))
    return settings


def loop_settings(cfg: DictConfig) -> LoopSettings:
    """The budget and schedule a :class:`Run` follows."""
    return LoopSettings(
        frames=cfg.frames, frames_per_batch=cfg.collect.frames_per_batch,
        init_random_frames=cfg.collect.init_random_frames,
        updates_per_frame=cfg.sac.updates_per_frame, eval_every=cfg.eval.every,
        eval_episodes=cfg.eval.episodes, checkpoint_every=cfg.checkpoint_every,
        eval_seed=cfg.eval.seed,
    )


def make_evaluator(domain: Domain, episodes: int, seed: int, device: str = "cpu") -> Evaluator:
    """Deterministic evaluation episodes on the domain's evaluation env."""
    return Evaluator(lambda s, n: domain.make_eval_env(n, s, device=device), episodes, seed, domain.failure_key)


def run_counts(run: Run, cfg: DictConfig) -> dict[str, Any]:
    """What eval.json records of how a run computed."""
    return {"frames": run.frames, "updates": run.updates, "wall_seconds": round(run.wall_seconds, 2),
            "threads": torch.get_num_threads(), "sac_updater": resolved_updater(cfg),
            "sac_bf16": isinstance(run.updater, FusedSACUpdater) and run.updater.bf16}


def finish_run(run: Run, setup: RunSetup, cfg: DictConfig, extra: dict[str, Any] | None = None,
               measure: Callable[[TensorDictBase], dict[str, float]] | None = None) -> dict[str, Any]:
    """Final deterministic evaluation; writes the run's figures, trajectories, curve and eval.json.

    ``measure(episodes)`` adds method-specific measures of the evaluation episodes.
    """
    metrics, episodes = run.evaluate()
    run.write_history()
    save_learning_curves(run.history, setup.run_dir / "learning_curves.png",
                         title=f"{cfg.method.upper()} on {setup.domain.name.upper()}, seed {cfg.seed}")
    extra = {**run_counts(run, cfg), **(extra or {})}
    return write_results(setup, cfg.method, cfg.seed, metrics, episodes, extra,
                         measure, policy=run.policy, eval_seed=cfg.eval.seed)


def believed_world_results(run: Run, domain: Domain, episodes: int, seed: int, run_dir: Path,
                           device: str = "cpu", belief: Any = None) -> dict[str, Any]:
    """The policy in the human's believed world (what she expects to see), for ``world=human``.

    Writes ``expected_trajectories.pt`` (and, where the domain draws one, ``expected_paths.png``);
    returns the metrics there.
    """
    env = domain.make_eval_env(episodes, seed, world="human", device=device, belief=belief)
    data = run_episodes(env, run.policy, domain.horizon)
    save_eval_trajectories(data, run_dir / "expected_trajectories.pt")
    domain.save_believed_figures(run_dir, data)
    return {"world": "human", "believed_world": episode_metrics(data, domain.failure_key)}


def write_results(
    setup: RunSetup, method: str, seed: int, metrics: dict[str, float], episodes: TensorDictBase,
    extra: dict[str, Any], measure: Callable[[TensorDictBase], dict[str, float]] | None = None,
    policy: Any = None, eval_seed: int = 0,
) -> dict[str, Any]:
    """Writes a run's eval_trajectories.pt, figures and, last, eval.json; returns eval.json's content.

    ``peak_rss_mb`` in eval.json is this process's peak resident memory when it is written.
    """
    domain, run_dir = setup.domain, setup.run_dir
    metrics = {**metrics, **domain.episode_measures(episodes)}
    if measure is not None:
        metrics.update(measure(episodes))
    counts = {k: extra[k] for k in ("frames", "updates", "wall_seconds") if k in extra}
    # The process's peak so far: a grid task's (one run or one stacked group per process), and
    # since its last start when it resumed.
    counts["peak_rss_mb"] = peak_resident_mb()
    result: dict[str, Any] = {  # counts first, then measures, then the method's own keys
        "method": method, "domain": domain.name, "seed": seed,
        **counts, **metrics, **{k: v for k, v in extra.items() if k not in counts},
    }
    save_eval_trajectories(episodes, run_dir / "eval_trajectories.pt")
    title = (f"{method.upper()} on {domain.name.upper()}: success "
             f"{metrics['success_rate']:.0%}, return {metrics['return_mean']:.1f}")
    step = int(result.get("frames", 0))
    domain.save_figures(run_dir, episodes, title, policy, setup.logger, step, eval_seed)
    log_final_figures(setup.logger, run_dir, step)
    write_eval_json(run_dir, result)
    if setup.logger is not None:
        for key in ("return_mean", "success_rate", "failure_rate"):
            setup.logger.log_scalar(f"final/{key}", float(metrics[key]), step=step)
        finish_logger(setup.logger)
    return result


def write_eval_json(run_dir: Path, result: dict[str, Any]) -> None:
    """Atomically writes ``eval.json``, the marker of a finished run."""
    text = (json.dumps(result, indent=2) + "\n").encode()
    atomic_write(Path(run_dir) / "eval.json", lambda f: f.write(text))


def run_cli(train: Callable[[DictConfig], dict[str, Any]], cfg: DictConfig,
            summary: Callable[[dict[str, Any]], str]) -> None:
    """A recipe's entry point: train, print a one-line summary; a bad input prints
    ``error: ...`` (one line naming the value and what is allowed) and exits with status 2. In a
    hydra sweep (``-m``) a refused job prints its line and the sweep goes on to the next job;
    :func:`cli_main` exits with status 2 at the end."""
    try:
        result = train(cfg)
    except (ConfigError, LayoutError, CheckpointError) as err:  # RunFolderError is a ConfigError
        print(f"error: {err}", file=sys.stderr)
        if in_hydra_sweep():
            REFUSED_JOBS.append(str(err))
            return
        sys.exit(2)
    except AtomicWriteError as err:  # a full disk: the last checkpoint is whole, so resume= works
        print(f"error: {err.strerror}", file=sys.stderr)
        sys.exit(1)
    print(f"{summary(result)} ({result['wall_seconds']:.0f} s) -> {cfg.run_dir}")


REFUSED_JOBS: list[str] = []  # the refusals of a hydra sweep's jobs, in this process


def in_hydra_sweep() -> bool:
    """True inside a job of ``python recipes/<recipe>.py -m ...`` (hydra's multirun)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def sweep_group(domain: str) -> str | None:
    """A hydra sweep's W&B group, ``<domain>-sweep-<its folder's name>`` (the sweep's start time);
    None outside a sweep."""
    if not in_hydra_sweep():
        return None
    from hydra.core.hydra_config import HydraConfig

    return f"{domain}-sweep-{Path(HydraConfig.get().sweep.dir).name}"


def broken_yaml(folders: list[Path]) -> str | None:
    """The first YAML file under ``folders`` that does not parse, as one line; None if all do."""
    for folder in folders:
        for path in sorted(folder.rglob("*.yaml")):
            try:
                yaml.safe_load(path.read_text())
            except yaml.YAMLError as err:
                mark = getattr(err, "problem_mark", None)
                where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
                problem = getattr(err, "problem", None) or type(err).__name__
                return f"{path} is not valid YAML{where}: {problem}; allowed: a file that parses as YAML"
            except (OSError, UnicodeDecodeError) as err:
                return f"{path} cannot be read ({err}); allowed: a readable UTF-8 YAML file"
    return None


def config_folders(argv: list[str]) -> list[Path]:
    """The package's configs and the ``hydra.searchpath=[file://...]`` folders a command adds."""
    folders = [Path(str(resources.files("eps_torchrl.configs")))]
    for arg in argv:
        if arg.lstrip("+").startswith("hydra.searchpath="):
            for entry in arg.split("=", 1)[1].strip("[]").split(","):
                entry = entry.strip().strip("'\"")
                if entry.startswith("file://") and Path(entry[len("file://"):]).is_dir():
                    folders.append(Path(entry[len("file://"):]))
    return folders


def cli_main(main: Callable[[], None], argv: list[str] | None = None) -> None:
    """A recipe's ``__main__``: a YAML file that does not parse is refused in one line before
    hydra composes the config (hydra reports it as a long stack trace); then ``main()``."""
    REFUSED_JOBS.clear()  # a sweep's refusals are this command's only
    problem = broken_yaml(config_folders(sys.argv[1:] if argv is None else argv))
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        sys.exit(2)
    main()
    if REFUSED_JOBS:  # a sweep's refused jobs, each reported in its line as it was refused
        print(f"error: {len(REFUSED_JOBS)} job(s) of the sweep were refused (above)", file=sys.stderr)
        sys.exit(2)


def save_eval_trajectories(episodes: TensorDictBase, path: Path) -> None:
    """Saves the evaluation episodes as a TensorDict (load with :func:`load_eval_trajectories`)."""
    episodes = episodes.detach().cpu()
    atomic_write(path, lambda f: torch.save(episodes, f))


def load_eval_trajectories(path: str | Path) -> TensorDictBase:
    """Reads ``eval_trajectories.pt`` back as a TensorDict ``[episodes, horizon]``."""
    return load_trajectories(path)


__all__ = [
    "BuiltRun", "RunSetup", "believed_world_results", "cli_main", "finish_run", "load_eval_trajectories",
    "loop_settings", "make_evaluator", "prepare_run", "run_cli", "sac_settings", "seed_everything",
    "write_results",
]
