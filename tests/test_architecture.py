"""The composition's boundaries, checked on the source: one domain interface, config objects only in
the recipes and their support, TorchRL's private state in one adapter."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch
from helpers import REPO
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import SliceSampler
from torchrl.objectives import SACLoss, SoftUpdate

from eps_torchrl.envs import make_navigation
from eps_torchrl.modules import make_sac_actor, make_sac_qvalue
from eps_torchrl.training.collector_state import PRIVATE_ATTRIBUTES, collector_state, restore_collector_state

PACKAGE = REPO / "eps_torchrl"
DOMAIN_IMPLEMENTATIONS = {*(PACKAGE / "envs" / name for name in ("domain.py", "domains.py", "layout.py")),
                          *(PACKAGE / "envs" / "highway").glob("*.py")}
CONFIG_READERS = {PACKAGE / "training" / name for name in ("config.py", "run.py", "preference_outputs.py",
                                                            "trained.py")}
ADAPTER = PACKAGE / "training" / "collector_state.py"


def sources(*roots: Path) -> dict[Path, str]:
    return {p: p.read_text() for root in roots for p in sorted(root.rglob("*.py"))}


def test_no_branch_on_the_domain_kind_outside_the_domain_implementations() -> None:
    kind = re.compile(r"isinstance\([^)]*\b(DrivingDomain|NavigationDomain|Layout)\b|is_driving|"
                      r"[\"']kind[\"']\)?\s*==\s*[\"']driving")
    found = [f"{p.relative_to(REPO)}: {m.group(0)}" for p, text in sources(PACKAGE, REPO / "recipes").items()
             if p not in DOMAIN_IMPLEMENTATIONS for m in kind.finditer(text)]
    assert not found, found


def test_config_objects_stay_in_the_recipes_and_their_support() -> None:
    found = [str(p.relative_to(REPO)) for p, text in sources(PACKAGE).items()
             if p not in CONFIG_READERS and re.search(r"\b(DictConfig|OmegaConf)\b", text)]
    assert not found, f"modules below the recipes that read hydra configs: {found}"


def torchrl_private_names() -> set[str]:
    """The underscore attributes of the TorchRL objects a run holds (collector, buffer, storage,
    sampler, loss, target updater), as instances have them in the installed TorchRL."""
    env = make_navigation("d1", batch_size=2, seed=0)
    actor = make_sac_actor(2, env.action_spec_unbatched, hidden=(8,), obs_range=(0.0, 7.0))
    qvalue = make_sac_qvalue(2, 2, hidden=(8,), obs_range=(0.0, 7.0))
    loss = SACLoss(actor, qvalue, action_spec=env.action_spec_unbatched)
    collector = Collector(env, actor, frames_per_batch=4, total_frames=-1,
                          auto_register_policy_transforms=False)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(8, ndim=2),
                                    sampler=SliceSampler(slice_len=2, traj_key=("collector", "traj_ids")))
    objects = [collector, buffer, buffer.storage, buffer.sampler, loss, SoftUpdate(loss, tau=0.1)]
    names = {n for obj in objects for n in dir(obj) if n.startswith("_") and not n.startswith("__")}
    collector.shutdown()
    return names - {"_modules", "_parameters", "_buffers", "_forward_hooks", "_forward_pre_hooks",
                    "_backward_hooks", "_state_dict_hooks", "_load_state_dict_pre_hooks",
                    "_non_persistent_buffers_set", "_is_full_backward_hook"}


def test_no_private_torchrl_attribute_outside_the_one_adapter() -> None:
    private = torchrl_private_names()
    assert set(PRIVATE_ATTRIBUTES) <= private  # the adapter's names are still TorchRL's
    found = []
    for path, text in sources(PACKAGE, REPO / "recipes", REPO / "examples").items():
        if path == ADAPTER:
            continue
        for m in re.finditer(r"(\w+)\.(_[a-z]\w*)\b", text):
            if m.group(2) in private and m.group(1) != "self":
                found.append(f"{path.relative_to(REPO)}: {m.group(0)}")
    assert not found, found


def test_the_adapter_continues_a_collector_exactly() -> None:
    """Saved mid-run and restored into a fresh collector, the next batch is the same batch."""
    def collector(seed: int) -> Collector:
        env = make_navigation("d1", batch_size=2, seed=seed, exploring_starts=0.5)
        return Collector(env, None, frames_per_batch=20, total_frames=-1, auto_register_policy_transforms=False)

    first = collector(0)
    batches = iter(first)
    next(batches)
    torch.manual_seed(3)
    state = collector_state(first)
    expected = next(batches)
    again = collector(1)  # another seed: the restored state must override it
    restore_collector_state(again, state)
    torch.manual_seed(3)
    got = next(iter(again))
    first.shutdown()
    again.shutdown()
    assert torch.equal(got["observation"], expected["observation"])
    assert torch.equal(got["collector", "traj_ids"], expected["collector", "traj_ids"])


def test_the_adapter_says_what_moved_when_torchrl_renames_its_internals() -> None:
    from eps_torchrl.training.collector_state import CollectorStateError

    class Renamed:
        pass

    with pytest.raises(CollectorStateError, match=r"Collector lacks \['_carrier', '_traj_pool'\]"):
        collector_state(Renamed())


def test_every_module_imports_first_without_a_cycle() -> None:
    """Each module of the package imported first, in a fresh state of the package: a circular
    import shows up only for some orders, so every module gets its turn."""
    import subprocess
    import sys

    script = """
import importlib, pkgutil, sys
import eps_torchrl
names = [m.name for m in pkgutil.walk_packages(eps_torchrl.__path__, "eps_torchrl.")
         if not m.name.endswith("__main__") and ".labelling.static" not in m.name]
failed = []
for name in names:
    for loaded in [k for k in sys.modules if k == "eps_torchrl" or k.startswith("eps_torchrl.")]:
        del sys.modules[loaded]
    try:
        importlib.import_module(name)
    except Exception as err:  # a cycle is an ImportError; anything else is as bad
        failed.append(f"{name}: {type(err).__name__}: {err}")
print(len(names)); print("\\n".join(failed))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=240, cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    count, *failed = done.stdout.strip().splitlines()
    assert int(count) > 40 and not failed, failed
