"""What the test modules share: the recipes' tiny budgets, composing and running a recipe, a
synthetic human for a layout defined in a test, and the small data every part is fed.

Test modules import from here (``from helpers import ...``), never from one another.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

REPO = Path(__file__).resolve().parents[1]

# ---------------------------------------------------------------------- tiny budgets
# A SAC run of 400 frames on D1: 4 envs, 32x32 nets, evaluated and checkpointed every 200; one
# torch thread, as conftest sets (a second one only costs at these sizes, and much when busy).
TINY_SAC = ["frames=400", "collect.frames_per_batch=100", "collect.num_envs=4",
            "collect.init_random_frames=200", "sac.hidden=[32,32]", "sac.batch_size=32",
            "sac.buffer_size=2000", "eval.episodes=8", "eval.every=200", "checkpoint_every=200", "threads=1"]
# A preference run (EPS, DRLHP) of 600 frames: two rounds of 20 queries from frame 200.
TINY_EPS = [*TINY_SAC[1:], "frames=600", "preferences.start_after=200", "preferences.query_every=200",
            "preferences.queries=40", "preferences.pairs_per_query=20", "preferences.candidates=40",
            "preferences.segment_length=5", "preferences.dynamics_steps=5", "preferences.reward_epochs=2",
            "logger=none"]
# The driving domain: 300 frames on 2 envs; its preference runs query from frame 100.
TINY_HIGHWAY = ["domain=highway", "frames=300", "collect.frames_per_batch=100", "collect.num_envs=2",
                "collect.init_random_frames=100", "sac.hidden=[32,32]", "sac.batch_size=32",
                "sac.buffer_size=2000", "eval.episodes=2", "eval.every=300", "checkpoint_every=100",
                "logger=none", "threads=1"]
HIGHWAY_PREFS = ["preferences.start_after=100", "preferences.query_every=100", "preferences.queries=30",
                 "preferences.pairs_per_query=10", "preferences.candidates=20", "preferences.segment_length=5",
                 "preferences.dynamics_steps=5", "preferences.reward_epochs=2"]
# The reproduction grid's runs: the SAC budget (the grid sets their threads itself).
TINY_GRID = tuple(o for o in TINY_SAC if not o.startswith("threads="))

# ---------------------------------------------------------------------- recipes
TRAIN = {"sac": "train_sac", "eps_sac": "train_eps", "drlhp": "train_drlhp",
         "policy_shaping": "train_policy_shaping"}
_RECIPES: dict[str, ModuleType] = {}


def load_recipe(name: str) -> ModuleType:
    """Imports ``recipes/<name>.py`` once as a module (recipes are scripts, not package modules)."""
    if name not in _RECIPES:
        path = REPO / "recipes" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"recipe_{name}", path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        _RECIPES[name] = module
    return _RECIPES[name]


def recipe_config(name: str, run_dir: Path | str, *overrides: str,
                  domain: Mapping[str, Any] | None = None) -> DictConfig:
    """``configs/<name>.yaml`` composed with ``overrides``; ``domain``: a layout mapping in place
    of the shipped one (a layout the test defines)."""
    load_recipe(name)  # registers the config schemas
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose(name, overrides=[*overrides, f"run_dir={run_dir}"])
    if domain is not None:
        cfg.domain = OmegaConf.create(dict(domain))
    return cfg


TINY = {"sac": TINY_SAC, "eps_sac": TINY_EPS, "drlhp": TINY_EPS, "policy_shaping": ["eval.episodes=8"]}


def tiny_config(name: str, run_dir: Path | str, *overrides: str,
                domain: Mapping[str, Any] | None = None) -> DictConfig:
    """A recipe's config at its tiny budget (``TINY[name]``), then ``overrides``."""
    return recipe_config(name, run_dir, *TINY[name], *overrides, domain=domain)


def run_recipe(name: str, cfg: DictConfig) -> dict[str, Any]:
    """Trains (or resumes) a recipe's run as its command line would; returns eval.json's content."""
    return getattr(load_recipe(name), TRAIN[name])(cfg)


@contextmanager
def synthetic_human_for(layout_name: str, belief: Mapping[str, Any]) -> Iterator[None]:
    """Within the block, the default human of layout ``layout_name`` holds ``belief`` (a
    ``configs/belief`` mapping: ``terrain``, ``pit_fear``), read from a temporary folder."""
    import eps_torchrl.humans.synthetic as synthetic

    with tempfile.TemporaryDirectory() as folder, pytest.MonkeyPatch.context() as patch:
        (Path(folder) / f"{layout_name}.yaml").write_text(yaml.safe_dump({"belief": dict(belief)}))
        patch.setattr(synthetic, "belief_dir", lambda: Path(folder))
        yield


# ---------------------------------------------------------------------- data
def rollout_pairs(n: int = 4, k: int = 5, seed: int = 0, domain: str = "d1",
                  exploring_starts: float = 0.0) -> TensorDictBase:
    """``[n, 2, k]`` segment pairs of seeded random actions (the seed fixes env and actions)."""
    from eps_torchrl.envs import make_navigation

    env = make_navigation(domain, batch_size=2 * n, seed=seed, exploring_starts=exploring_starts)
    torch.manual_seed(seed)  # the random actions
    return env.rollout(k, break_when_any_done=False).reshape(n, 2, k)


def filled_buffer(frames: int = 2000, transform=None) -> TensorDictReplayBuffer:
    """A ``[time, env]`` replay buffer of ``frames`` random D1 steps from 8 envs, as a run's."""
    from eps_torchrl.envs import make_navigation

    env = make_navigation("d1", batch_size=8, seed=0, exploring_starts=0.5)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10_000, ndim=2), batch_size=64,
                                    transform=transform, prefetch=None)
    collector = Collector(env, None, frames_per_batch=400, total_frames=frames, init_random_frames=frames)
    for batch in collector:
        buffer.extend(batch)
    collector.shutdown()
    return buffer


@dataclass
class PreferenceParts:
    """What a preference recipe's ``build`` made, by name."""

    buffer: Any
    shaping: Any
    learner: Any
    domain: Any
    built: Any


def preference_parts(cfg: DictConfig) -> PreferenceParts:
    """The parts the EPS or DRLHP recipe builds for ``cfg`` (untrained; its run_dir is made)."""
    built = load_recipe("drlhp" if cfg.method == "drlhp" else "eps_sac").build(cfg)
    learner = built.run.preferences
    return PreferenceParts(built.run.buffer, learner.shaping, learner, built.setup.domain, built)


def shaped_sample(cfg: DictConfig, batch: int = 64):
    """A preference recipe's shaping buffer filled with 4 x 20 seeded random steps of its
    domain: returns a sampled batch and the normalised ``u`` of its state-actions (flat)."""
    parts = preference_parts(cfg)
    env = parts.domain.make_env(4, 0)
    torch.manual_seed(0)
    parts.buffer.extend(env.rollout(20, break_when_any_done=False))  # [env, time]: stored [time, env]
    assert parts.buffer.storage.shape == (20, 4)
    sample = parts.buffer.sample(batch)
    u = parts.shaping.normalizer(parts.shaping.surrogate_u(sample.select("observation", "action")))
    return sample, u.reshape(-1)


# ---------------------------------------------------------------------- people, simulated
def request(url: str, body: bytes | dict | None = None, headers: dict | None = None):
    """(status, decoded JSON) of a GET, or of a POST when ``body`` is given."""
    data = json.dumps(body).encode() if isinstance(body, dict) else body
    req = urllib.request.Request(url, data=data, headers=headers or {},
                                 method="POST" if data is not None else "GET")
    try:
        with urllib.request.urlopen(req, timeout=10) as reply:
            return reply.status, json.loads(reply.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


def answer_like_a_person(info: Path, who: str, stop: threading.Event) -> None:
    """Polls the service a recipe started and answers every pair: 'left' if its path is longer."""
    while not info.exists() and not stop.is_set():
        time.sleep(0.05)
    while not stop.is_set():
        url = json.loads(info.read_text())["url"]
        base, token = url.split("/instructions")[0], json.loads(info.read_text())["token"]
        try:
            status, body = request(f"{base}/api/next?token={token}&who={who}")
        except OSError:  # between runs: no service yet, or a stopped one
            time.sleep(0.05)
            continue
        pair = body.get("pair")
        if pair is None:
            time.sleep(0.05)
            continue
        points = {s: pair[s]["points"] for s in ("left", "right")}
        length = {s: sum(math.dist(p, q) for p, q in zip(pts[:-1], pts[1:], strict=True))
                  for s, pts in points.items()}
        request(f"{base}/api/answer?token={token}",
                {"pair_id": pair["id"], "who": who, "choice": "left" if length["left"] > length["right"]
                 else "right"})
