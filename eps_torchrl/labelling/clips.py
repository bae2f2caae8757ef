"""What the page shows for a pair: navigation paths over the domain picture, or frame clips.

A clip is JSON: ``{"kind": "path", "size": size, "points": [[x, y], ...]}`` (the page animates the
path over ``/domain.png``, which covers the world square ``[0, size]^2`` exactly), or
``{"kind": "frames", "frames": ["data:image/png;base64,...", ...]}`` for rendered scenes.
"""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDictBase  # noqa: E402

from eps_torchrl.envs.layout import Layout  # noqa: E402
from eps_torchrl.evaluation.plots import draw_domain  # noqa: E402


def segment_points(segment: TensorDictBase) -> list[list[float]]:
    """Positions ``s_0 .. s_k`` of one segment ``[k]`` as a list of ``[x, y]``."""
    obs = segment["observation"][..., :2]
    last = segment["next", "observation"][-1:, :2]
    return [[round(float(x), 4), round(float(y), 4)] for x, y in torch.cat([obs, last]).tolist()]


def navigation_clips(pairs: TensorDictBase, size: int) -> list[dict[str, Any]]:
    """One ``{"left", "right"}`` clip description per pair ``[n, 2, k]`` (left = first segment)."""
    return [{side: {"kind": "path", "size": size, "points": segment_points(pairs[i, j])}
             for j, side in enumerate(("left", "right"))} for i in range(pairs.shape[0])]


def frame_clip(frames: Sequence[bytes]) -> dict[str, Any]:
    """A clip of PNG frames (e.g. rendered highway scenes), embedded so nothing loads remotely."""
    return {"kind": "frames",
            "frames": ["data:image/png;base64," + base64.b64encode(f).decode() for f in frames]}


def domain_png(layout: Layout, pixels: int = 480) -> bytes:
    """The domain picture with no margins, so pixel ``(0, 0)`` is world ``(0, size)``."""
    fig = plt.figure(figsize=(pixels / 100, pixels / 100), dpi=100)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    draw_domain(layout, ax)
    ax.set_axis_off()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
