"""TorchRL loggers for the recipes: W&B (offline by default), CSV, or none."""

from __future__ import annotations

from collections.abc import Mapping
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
    group: str | None = None,
    job_type: str | None = None,
    tags: list[str] | None = None,
) -> Logger | None:
    """A logger writing under ``run_dir``; ``None`` for ``backend="none"``.

    W&B runs offline unless ``mode="online"`` (no network or account needed; sync later
    with ``wandb sync run_dir/wandb/offline-run-*``). ``run_id`` lets a resumed run append
    to the same W&B run. ``group``, ``job_type`` and ``tags`` are the W&B run's identity, by
    which the UI groups and filters runs (:func:`run_identity`).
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
                         log_env_packages=False, reinit="create_new", group=group, job_type=job_type,
                         tags=list(tags or []))
    return logger


def flat_config(config: dict, prefix: str = "") -> dict:
    """A nested config as dotted keys (``preferences.queries``), the form W&B filters and groups by."""
    out = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(flat_config(value, f"{name}."))
        else:
            out[name] = value
    return out


def job_type(config: dict) -> str | None:
    """The method, with EPS's variants told apart as the grid names them: ``eps_oracle`` (the
    exact ``u_H``) and ``eps_unbiased`` (her belief is the true dynamics)."""
    method = config.get("method")
    if method == "eps" and config.get("oracle"):
        return "eps_oracle"
    if method == "eps" and (config.get("human") or {}).get("kind") == "unbiased":
        return "eps_unbiased"
    return method


def run_name(config: dict, domain: str) -> str:
    """A run's display name: its job type, domain, lambda (where it has one) and seed,
    ``eps-d1-lam1-seed0``."""
    lam = config.get("lam")
    return "-".join([str(job_type(config)), domain, *([f"lam{lam:g}"] if lam is not None else []),
                     f"seed{config.get('seed')}"])


def run_identity(config: dict, domain: str, default_group: str | None = None) -> dict:
    """A run's W&B identity from its resolved config: the flat config (``domain`` as its name,
    the layout under ``domain_spec.*``), ``name`` (:func:`run_name`), ``group``
    (``logger.group``, else ``default_group``, else the domain), ``job_type``
    (:func:`job_type`) and ``tags`` (the human, the oracle, the world, ``logger.tags``)."""
    logger = config.get("logger") or {}
    flat = flat_config({k: v for k, v in config.items() if k != "domain"})
    flat.update(flat_config({"domain_spec": config.get("domain") or {}}), domain=domain)
    human = config.get("human") or {}
    tags = [f"human={human['kind']}"] if human.get("kind") else []
    tags += ["oracle"] if config.get("oracle") else []
    tags += [f"world={config['world']}"] if config.get("world", "agent") != "agent" else []
    tags += [str(t) for t in logger.get("tags") or []]
    return {"config": flat, "name": run_name(config, domain), "job_type": job_type(config), "tags": tags,
            "group": logger.get("group") or default_group or domain}


def finish_logger(logger: Logger | None, exit_code: int = 0) -> None:
    """Finishes a W&B run (flushes and closes its files; ``exit_code`` 1 marks it failed). In one
    process (a stacked group, a hydra sweep) an unfinished run stays open beside the next."""
    if isinstance(logger, WandbLogger):
        logger.experiment.finish(exit_code=exit_code)


def wandb_run_id(logger: Logger | None) -> str | None:
    """The W&B run id (saved in checkpoints so a resumed run continues the same run)."""
    if isinstance(logger, WandbLogger):
        return logger.experiment.id
    return None


def own_wandb_service(environ: Mapping[str, str]) -> dict[str, str]:
    """``environ`` without ``WANDB_SERVICE``: a process that has used W&B names its own W&B service
    there, and a child that inherits it logs through the parent's service, whose files are lost
    if the parent ends first; each recipe process starts its own."""
    return {k: v for k, v in environ.items() if k != "WANDB_SERVICE"}
