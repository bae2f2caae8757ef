"""Measures and clips of the driving domain: held-out raters' 1-10 marks of test drives, and GIFs.

Marks follow appendix A.2's test phase: raters who did not answer training queries watch
each method's drives on the test road and mark them 1-10 (here: synthetic raters, see
:mod:`eps_torchrl.humans.raters`).
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from eps_torchrl.envs.highway.domain import DrivingDomain
from eps_torchrl.evaluation.rollouts import MASK
from eps_torchrl.utils.atomic import atomic_write


def split_episodes(episodes: TensorDictBase) -> list[TensorDictBase]:
    """The masked episodes ``[B, T]`` of :func:`run_episodes` as a list of unpadded drives ``[T_i]``."""
    lengths = episodes[MASK].sum(1).tolist()
    return [episodes[b, : int(n)] for b, n in enumerate(lengths)]


def test_marks(domain: DrivingDomain, episodes: TensorDictBase, seed: int = 0) -> torch.Tensor:
    """Every held-out test rater's 1-10 marks of the drives: ``[raters, episodes]``."""
    from eps_torchrl.humans.raters import RaterPanel

    _, test = domain.panels()
    return RaterPanel(test, horizon=domain.horizon, seed=seed).mark(split_episodes(episodes))


@torch.no_grad()
def record_drive(policy: TensorDictModuleBase, domain: DrivingDomain, road: str, seed: int) -> list[np.ndarray]:
    """RGB frames of one deterministic drive of ``policy`` on ``road`` (rendered off-screen)."""
    if not os.environ.get("XDG_RUNTIME_DIR"):  # SDL prints an error line without one (headless machines)
        os.environ["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="sdl-runtime-")
    env = domain.make_road_env(road, num_envs=1, seed=seed)
    scene = env.scenes[0]
    scene.render_mode = "rgb_array"
    td = env.reset()
    frames = [scene.render()]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(domain.horizon):
            td = env.step(policy(td))
            frames.append(scene.render())
            if bool(td["next", "done"].any()):
                break
            td = td["next"]
    env.close()
    return frames


def save_gif(frames: list[np.ndarray], path: str | Path, fps: int = 4) -> Path:
    """Writes the frames as a looping GIF (Pillow, which matplotlib already needs)."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps),
                   loop=0)
    return atomic_write(path, lambda f: f.write(buffer.getvalue()))  # a kill leaves no half GIF


def log_video(logger, name: str, gif: str | Path, step: int = 0) -> bool:
    """Logs a saved GIF to the W&B video panel when ``logger`` is TorchRL's W&B logger; else nothing.

    The file is handed to ``wandb.Video`` as is: TorchRL's ``log_video`` re-encodes arrays
    with moviepy, which a GIF does not need.
    """
    from torchrl.record.loggers.wandb import WandbLogger

    if not isinstance(logger, WandbLogger):
        return False
    import wandb

    # log_metrics: the video is charted against its group's step (env frames), as the scalars are
    logger.log_metrics({name: wandb.Video(str(gif), format="gif")}, step=step)
    return True
