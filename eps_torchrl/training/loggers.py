"""TorchRL loggers for the recipes: W&B (offline by default), CSV, or none."""

from __future__ import annotations

from pathlib import Path

from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger
from torchrl.record.loggers.wandb import WandbLogger

BACKENDS = ("wandb", "csv", "none")
WANDB_MODES = ("offline", "online", "disabled")


def make_logger(
    backend: str,
    run_dir: str | Path,
    exp_name: str,
    project: str = "eps_torchrl",
    mode: str = "offline",
    config: dict | None = None,
    run_id: str | None = None,
) -> Logger | None:
    """A logger writing under ``run_dir``; ``None`` for ``backend="none"``.

    W&B runs offline unless ``mode="online"`` (no network or account needed; sync later
    with ``wandb sync run_dir/wandb/offline-run-*``). ``run_id`` lets a resumed run append
    to the same W&B run.
    """
    if backend not in BACKENDS:
        raise ValueError(f"logger.backend={backend!r} is not allowed; allowed: {list(BACKENDS)}")
    run_dir = Path(run_dir)
    if backend == "none":
        return None
    if backend == "csv":
        return CSVLogger(exp_name=exp_name, log_dir=str(run_dir / "logs"))
    if mode not in WANDB_MODES:
        raise ValueError(f"logger.mode={mode!r} is not allowed; allowed: {list(WANDB_MODES)}")
    # mode= (not offline=True): offline=True sets a process-wide env variable (TORCHRL_NOTES).
    # reinit="create_new": several runs in one process (a stacked group) each keep their own
    # W&B run; by default a second wandb.init finishes the first.
    logger = WandbLogger(exp_name=exp_name, save_dir=str(run_dir), project=project, mode=mode,
                         id=run_id, resume="allow" if run_id else None, config=config,
                         log_env_packages=False, reinit="create_new")
    return logger


def wandb_run_id(logger: Logger | None) -> str | None:
    """The W&B run id (saved in checkpoints so a resumed run continues the same run)."""
    if isinstance(logger, WandbLogger):
        return logger.experiment.id
    return None
