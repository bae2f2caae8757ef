"""The examples run as a user would run them (python examples/<name>.py)."""

from __future__ import annotations

import runpy

import pytest
import torch
from helpers import REPO


def test_learn_and_reshape_gives_a_reshaped_sample(capsys: pytest.CaptureFixture[str]) -> None:
    """The README's composition snippet runs and prints the shape of a reshaped reward sample."""
    torch.manual_seed(0)
    runpy.run_path(str(REPO / "examples" / "learn_and_reshape.py"), run_name="__main__")
    assert capsys.readouterr().out.strip().endswith("torch.Size([256, 1])")
