"""Pictures and tables in a run's W&B charts: each evaluation's path figure, the final figures,
and a sample of every query round (what she was asked, her answer, the model's prediction).

Everything here does nothing unless the logger is TorchRL's ``WandbLogger``: a CSV or no logger
records scalars only. Media go through ``WandbLogger.log_metrics``, so each key gets its
group's step (``eval/paths`` is charted against ``eval/step``, env frames) as the scalars do.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.record.loggers import Logger
from torchrl.record.loggers.wandb import WandbLogger

from eps_torchrl.preferences.learner import QueryRound

DATA_DIR = "WANDB_DATA_DIR"  # where W&B stages artifacts (tables) before an upload or a sync

# The pictures a finished run has written, logged once under final/ (those that exist).
FINAL_FIGURES = ("paths.png", "expected_paths.png", "learning_curves.png")


def is_wandb(logger: Logger | None) -> bool:
    """True when ``logger`` takes media (TorchRL's W&B logger)."""
    return isinstance(logger, WandbLogger)


def log_media(logger: Logger | None, media: dict[str, Any], step: int) -> bool:
    """Logs W&B media objects (``wandb.Image``, ``wandb.Table``, ``wandb.Video``) at ``step``
    (env frames); False when the logger takes none."""
    if not is_wandb(logger) or not media:
        return False
    with staged_in(Path(logger.save_dir) / "wandb"):
        logger.log_metrics(media, step=step)
    return True


@contextlib.contextmanager
def staged_in(folder: Path) -> Iterator[None]:
    """W&B stages a logged table as an artifact file under ``$WANDB_DATA_DIR`` (by default in the
    user's home, where an offline run's tables would sit apart from the run and pile up over a
    grid). W&B reads the variable at each call and has no per-run setting, so it points into the
    run's own ``wandb/`` folder for the call, unless the user set it."""
    if DATA_DIR in os.environ:
        yield
        return
    os.environ[DATA_DIR] = str(folder.resolve())
    try:
        yield
    finally:
        os.environ.pop(DATA_DIR, None)


def log_figure(logger: Logger | None, key: str, figure: Any, step: int) -> bool:
    """Logs a matplotlib figure or an image file as ``wandb.Image``; closes the figure either way."""
    import matplotlib.pyplot as plt

    try:
        if not is_wandb(logger):
            return False
        import wandb

        return log_media(logger, {key: wandb.Image(str(figure) if isinstance(figure, (str, Path)) else figure)},
                         step)
    finally:
        if not isinstance(figure, (str, Path)):
            plt.close(figure)


def log_final_figures(logger: Logger | None, run_dir: Path, step: int) -> list[str]:
    """Logs the pictures a finished run wrote (:data:`FINAL_FIGURES`) as ``final/<name>``."""
    logged = []
    for name in FINAL_FIGURES:
        path = Path(run_dir) / name
        if path.exists() and log_figure(logger, f"final/{Path(name).stem}", path, step):
            logged.append(name)
    return logged


class EvaluationFigure:
    """At every evaluation, logs the domain's picture of the episodes as ``eval/paths``.

    A hook for ``Run.on_evaluation``; ``figure(episodes, title)`` is the domain's
    ``evaluation_figure`` (``None``: the domain draws nothing per evaluation).
    """

    def __init__(self, figure: Callable[[TensorDictBase, str], Any], logger: Logger | None, name: str) -> None:
        self.figure, self.logger, self.name = figure, logger, name

    def __call__(self, episodes: TensorDictBase, frames: int) -> dict[str, float]:
        if is_wandb(self.logger):
            name = getattr(self.logger, "exp_name", None) or self.name  # the run's name: eps-d1-lam1-seed0
            figure = self.figure(episodes, f"{name} at {frames:,} frames")
            if figure is not None:
                log_figure(self.logger, "eval/paths", figure, frames)
        return {}


ANSWER_NAMES = {0.0: "second", 0.5: "equal", 1.0: "first"}


def answer_name(label: float, skipped: bool) -> str:
    """Her answer in words: ``first``, ``second``, ``equal``, ``skipped`` (else the label's value)."""
    if skipped:
        return "skipped"
    return ANSWER_NAMES.get(round(float(label), 3), f"{float(label):.2f}")


class QueryRoundTable:
    """Logs a sample of each query round as a ``wandb.Table`` (``prefs/round``, charted by frames).

    Its columns: frames, the pair's index in the dataset (``preferences.npz``), a picture of the
    two segments and each one's start and end (where ``picture(first, second)``, a domain's
    ``pair_picture``, draws one), her answer, who answered, and the model's ``P(first)`` before
    and after the round's refit.
    """

    COLUMNS = ("frames", "pair", "picture", "first", "second", "answer", "annotator", "model_before",
               "model_after")

    def __init__(self, logger: Logger | None, picture: Callable[[torch.Tensor, torch.Tensor], Any] | None,
                 sample: int = 8) -> None:
        if sample < 1:
            raise ValueError(f"sample={sample} is not allowed; allowed: >= 1")
        self.logger, self.picture, self.sample = logger, picture, sample

    @property
    def active(self) -> bool:
        """Whether rounds are logged at all (the learner skips the predictions otherwise)."""
        return is_wandb(self.logger)

    def __call__(self, round_: QueryRound) -> None:
        if not self.active:
            return
        import wandb

        answers, n = round_.answers, len(round_.answers)
        if n == 0:
            return
        rows = []
        for i in sample_indices(n, self.sample):
            row = {"frames": round_.frames, "pair": round_.first + i,
                   "answer": answer_name(answers.labels[i], bool(answers.skipped[i])),
                   "annotator": answers.annotator_of(i),
                   "model_before": None if round_.before is None else round(float(round_.before[i]), 3),
                   "model_after": None if round_.after is None else round(float(round_.after[i]), 3)}
            picture = self.picture(*segment_points(answers.pairs[i])) if self.picture is not None else None
            if picture is not None:  # segments are positions on a map: draw them, name their ends
                row["picture"] = wandb.Image(picture)
                row["first"], row["second"] = (segment_ends(answers.pairs[i, j]) for j in (0, 1))
            rows.append(row)
        # the map's columns only where the domain draws pairs (driving segments are kinematics)
        columns = [c for c in self.COLUMNS if all(c in r for r in rows)]
        table = wandb.Table(columns=columns, data=[[row[c] for c in columns] for row in rows])
        log_media(self.logger, {"prefs/round": table}, round_.frames)


def sample_indices(n: int, k: int) -> list[int]:
    """``k`` indices spread evenly over ``range(n)`` (all of them when ``n <= k``): deterministic,
    and drawing no random numbers, so logging never changes what a run trains."""
    if n <= k:
        return list(range(n))
    return sorted({round(i * (n - 1) / (k - 1)) for i in range(k)}) if k > 1 else [0]


def segment_points(pair: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """The positions ``s_0 .. s_k`` of a pair's two segments, ``[k + 1, 2]`` each."""
    return tuple(torch.cat([pair[j]["observation"][:, :2], pair[j]["next", "observation"][-1:, :2]])
                 for j in (0, 1))


def segment_ends(segment: TensorDictBase) -> str:
    """A segment's first and last position, ``"(x, y) -> (x, y)"``, as the table shows it."""
    start, end = segment["observation"][0, :2].tolist(), segment["next", "observation"][-1, :2].tolist()
    return f"({start[0]:.2f}, {start[1]:.2f}) -> ({end[0]:.2f}, {end[1]:.2f})"

