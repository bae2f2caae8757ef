"""A grid's summary as one W&B run: the claims and the table as ``wandb.Table``, the figures as
images, and every run's ``eval.json`` (with ``results.json`` and ``table.md``) as an artifact.

The grid's own runs are W&B runs in groups ``<grid>-<domain>`` (``<grid>`` is its folder's
name); the summary run, ``<grid>-summary``, is in the group ``<grid>`` with job type ``summary``,
so a workspace filters the grid in or out by group. Offline by default, like the runs: ``wandb
sync <report folder>/wandb/offline-run-*`` (the grid's folder, or ``--report DIR``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from eps_torchrl.reproduction.grid import Run, grid_name
from eps_torchrl.training.loggers import flat_config
from eps_torchrl.training.media import staged_in

CLAIM_COLUMNS = ("claim", "method", "domain", "lam", "seed", "value", "holds")
ROW_COLUMNS = ("domain", "method", "lam", "seeds", "return_mean", "return_mean_std", "success_rate",
               "explicability", "explicability_std", "win_rate_vs_sac", "pit_clearance",
               "preference_accuracy")


def table_of(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> Any:
    """A ``wandb.Table`` of ``rows`` (dicts), a missing cell as None."""
    import wandb

    return wandb.Table(columns=list(columns), data=[[row.get(c) for c in columns] for row in rows])


def log_grid_summary(dest: Path, summary: dict[str, Any], runs: Sequence[Run], root: Path,
                     figures: Sequence[Path], project: str = "eps_torchrl", mode: str = "offline") -> str:
    """Logs the summary run of a grid reported into ``dest`` (its runs' folders under ``root``);
    returns the W&B run's id. ``summary`` is :func:`~eps_torchrl.reproduction.summarise`'s, with
    ``summary["grid"]`` the grid's settings (its W&B config)."""
    import wandb

    dest, grid = Path(dest), grid_name(root)
    run = wandb.init(project=project, dir=str(dest), mode=mode, name=f"{grid}-summary", group=grid,
                     job_type="summary", config=flat_config(summary.get("grid", {})), reinit="create_new")
    with staged_in(dest / "wandb"):  # the artifact's and tables' files stay in the report's folder
        media: dict[str, Any] = {"claims": table_of(summary.get("claims", []), CLAIM_COLUMNS),
                                 "table": table_of(summary.get("rows", []), ROW_COLUMNS)}
        media.update({f"figures/{Path(p).stem}": wandb.Image(str(p)) for p in figures})
        run.log(media)
        held = [v["holds"] for v in summary.get("claims", [])]
        run.summary.update({"claims_held": sum(held), "claims": len(held), "runs": len(runs)})
        artifact = wandb.Artifact(f"{grid}-results", type="grid-results",
                                  description="each run's eval.json, the grid's results.json and table.md")
        for r in runs:
            if (root / r.name / "eval.json").is_file():
                artifact.add_file(str(root / r.name / "eval.json"), name=f"runs/{r.name}/eval.json")
        for name in ("results.json", "table.md"):
            if (dest / name).is_file():
                artifact.add_file(str(dest / name), name=name)
        run.log_artifact(artifact)
    run.finish()
    return run.id
