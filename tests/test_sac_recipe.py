"""The SAC recipe end to end on tiny budgets: outputs, loggers, exact resume, bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from helpers import REPO, TINY_SAC, load_recipe, recipe_config, tiny_config

from eps_torchrl.envs.domains import load_layout
from eps_torchrl.evaluation.measures import explicability, pit_clearance
from eps_torchrl.evaluation.rollouts import episode_paths
from eps_torchrl.humans import make_human
from eps_torchrl.training.run import load_eval_trajectories
from eps_torchrl.utils.cpu import usable_cores

sac = load_recipe("sac")
TINY = TINY_SAC


def config(run_dir: Path, *overrides: str):
    return tiny_config("sac", run_dir, *overrides)


@pytest.mark.parametrize("logger", ["none", "csv", "wandb"])
def test_tiny_run_writes_the_recipe_contract(tmp_path: Path, logger: str) -> None:
    run = tmp_path / logger
    result = sac.train_sac(config(run, f"logger={logger}", "threads=0"))
    saved = json.loads((run / "eval.json").read_text())
    assert saved == result
    for key in ("method", "domain", "seed", "frames", "return_mean", "return_std",
                "success_rate", "failure_rate", "episodes", "wall_seconds", "peak_rss_mb"):
        assert key in saved
    assert saved["peak_rss_mb"] > 50  # MiB: this process holds torch and the run
    assert saved["method"] == "sac" and saved["domain"] == "d1" and saved["frames"] == 400
    assert saved["episodes"] == 8 and 0.0 <= saved["success_rate"] <= 1.0
    assert saved["threads"] == usable_cores()  # threads=0: one per core it may use
    assert saved["sac_updater"] == "stacked"  # auto, on a navigation domain
    episodes = load_eval_trajectories(run / "eval_trajectories.pt")
    assert episodes.batch_size == torch.Size([8, 50]) and "mask" in episodes.keys()
    # the rates count the saved episodes by their flags at each one's last unmasked step
    last, rows = episodes["mask"].sum(1) - 1, torch.arange(8)
    for rate, flag in (("success_rate", "success"), ("failure_rate", "pit")):
        assert saved[rate] == pytest.approx(episodes["next", flag][rows, last].float().mean().item()), rate
    returns = (episodes["next", "reward"].squeeze(-1) * episodes["mask"]).sum(1)
    assert saved["return_mean"] == pytest.approx(returns.mean().item())
    assert saved["episode_length"] == pytest.approx((last + 1).float().mean().item())
    pit = load_layout("d1").pit
    assert saved["pit_clearance"] == pytest.approx(pit_clearance(episode_paths(episodes), pit))
    her = make_human("d1")  # scored as EPS runs are, so the table compares them without episodes
    assert saved["measured_with"] == her.name
    assert saved["explicability"] == pytest.approx(explicability(her, episodes)["explicability"])
    assert (run / "paths.png").stat().st_size > 1000
    assert (run / "checkpoints" / "last.pt").is_file()
    curve = json.loads((run / "learning_curve.json").read_text())
    assert [row["frames"] for row in curve] == [200, 400]
    if logger == "csv":
        scalars = list((run / "logs").rglob("eval/return_mean.csv"))
        assert scalars and scalars[0].read_text().strip()
    if logger == "wandb":
        assert list((run / "wandb").glob("offline-run-*"))


def _actor_state(run_dir: Path) -> dict[str, torch.Tensor]:
    state = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)
    return state["updater"]["loss"]


@pytest.mark.parametrize("update", ["stacked", "torchrl"])
def test_resume_equals_an_uninterrupted_run(tmp_path: Path, update: str) -> None:
    full = sac.train_sac(config(tmp_path / "full", "logger=none", f"sac.updater={update}"))
    assert full["sac_updater"] == update
    half = tmp_path / "half"
    sac.train_sac(config(half, "logger=none", "frames=200", f"sac.updater={update}"))
    resumed = sac.train_sac(
        config(half, "logger=none", f"sac.updater={update}", f"resume={half / 'checkpoints' / 'last.pt'}")
    )
    for key in ("frames", "updates", "return_mean", "return_std", "success_rate"):
        assert resumed[key] == full[key], key
    a, b = _actor_state(tmp_path / "full"), _actor_state(half)
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    ea = load_eval_trajectories(tmp_path / "full" / "eval_trajectories.pt")
    eb = load_eval_trajectories(half / "eval_trajectories.pt")
    assert torch.equal(ea["next", "observation"], eb["next", "observation"])


def test_a_torchrl_checkpoint_resumes_under_the_stacked_update(tmp_path: Path) -> None:
    """Checkpoints are the recipe's own whichever update wrote them (a run started before
    ``sac.updater`` defaulted to ``stacked`` resumes under it)."""
    run = tmp_path / "r"
    first = sac.train_sac(config(run, "logger=none", "frames=200", "sac.updater=torchrl"))
    before = _actor_state(run)
    resumed = sac.train_sac(config(run, "logger=none", f"resume={run / 'checkpoints' / 'last.pt'}"))
    assert (first["sac_updater"], resumed["sac_updater"]) == ("torchrl", "stacked")
    assert resumed["frames"] == 400 and resumed["updates"] == first["updates"] + 200  # 2 batches of 100
    after = _actor_state(run)
    assert not all(torch.equal(before[k], after[k]) for k in before)  # it trained on
    # sac.bf16 is how the step computes, like sac.updater: an fp32 checkpoint resumes in bf16
    bf16 = sac.train_sac(config(run, "logger=none", "frames=600", "sac.bf16=on",
                                f"resume={run / 'checkpoints' / 'last.pt'}"))
    assert bf16["sac_bf16"] is True and resumed["sac_bf16"] is False and bf16["frames"] == 600


def test_two_seeded_runs_are_identical_and_seeds_differ(tmp_path: Path) -> None:
    a = sac.train_sac(config(tmp_path / "a", "logger=none", "frames=200"))
    b = sac.train_sac(config(tmp_path / "b", "logger=none", "frames=200"))
    sac.train_sac(config(tmp_path / "c", "logger=none", "frames=200", "seed=1"))
    assert a["return_mean"] == b["return_mean"]
    sa, sb, sc = (_actor_state(tmp_path / k) for k in "abc")
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)


def test_resume_refuses_a_checkpoint_of_another_domain(tmp_path: Path) -> None:
    run = tmp_path / "r"
    sac.train_sac(config(run, "logger=none", "frames=200"))
    with pytest.raises(ValueError, match="checkpoint has domain="):
        sac.train_sac(config(tmp_path / "o", "logger=none", "domain=d2",
                             f"resume={run / 'checkpoints' / 'last.pt'}"))


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "recipes" / "sac.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=120)


@pytest.mark.parametrize(
    "args, message",
    [
        (["frames=0"], "frames=0 is not allowed; allowed: a positive number"),
        (["frames=450"], "frames=450 is not allowed; allowed: a multiple of collect.frames_per_batch=200"),
        (["logger.backend=tensorboardx"], "logger.backend='tensorboardx' is not allowed"),
        (["domain.start=[0,0]"], "start=[0, 0] is in a wall"),
        (["sac.compile=fastest"], "sac.compile='fastest' is not allowed"),
        (["+no_such_key=1"], "no_such_key is not a config key"),
        (["+sac.no_such_key=1"], "sac.no_such_key is not a config key"),
        (["resume=/nonexistent/last.pt"], "checkpoint file does not exist"),
        (["world=dream"], "world='dream' is not allowed; allowed: ['agent', 'human']"),
        (["threads=-1"], "threads=-1 is not allowed; allowed: a non-negative number"),
        (["sac.updater=fastest"],
         "sac.updater='fastest' is not allowed; allowed: ['auto', 'torchrl', 'stacked']"),
        (["domain=highway", "sac.updater=stacked"],
         "sac.updater='stacked' is not allowed on domain=highway"),
        (["sac.updater=stacked", "sac.compile=aot_eager"],
         "sac.compile='aot_eager' is not allowed with sac.updater=stacked"),
        (["sac.bf16=fast"], "sac.bf16='fast' is not allowed; allowed: ['auto', 'on', 'off']"),
        (["sac.bf16=on", "sac.updater=torchrl"], "sac.bf16='on' is not allowed with sac.updater='torchrl'"),
        (["domain=highway", "sac.bf16=auto"], "sac.bf16='auto' is not allowed with sac.updater='torchrl'"),
    ],
)
def test_bad_input_fails_before_training(tmp_path: Path, args: list[str], message: str) -> None:
    """In this process (a CLI call per case cost 7 s of imports); the CLI's own handling of the
    same errors (one line on stderr, exit 2) is tested below and in the corrupt-checkpoint test."""
    cfg = recipe_config("sac", tmp_path / "run", "logger=none", *args)
    with pytest.raises(ValueError, match=re.escape(message)):
        sac.train_sac(cfg)
    assert not (tmp_path / "run" / "checkpoints").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["domain=d9"], "Could not find 'domain/d9'"),
        (["no_such_key=1"], "no_such_key"),
        (["frames=abc"], "frames"),
        (["frames=0"], "frames=0 is not allowed; allowed: a positive number"),
    ],
)
def test_bad_input_on_the_command_line_fails_before_training(tmp_path: Path, args: list[str],
                                                             message: str) -> None:
    out = cli(*args, f"run_dir={tmp_path / 'run'}", "logger=none", cwd=tmp_path)
    assert out.returncode != 0
    assert message in out.stderr
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_corrupt_checkpoint_is_refused_and_left_alone(tmp_path: Path) -> None:
    bad = tmp_path / "last.pt"
    bad.write_bytes(b"not a checkpoint")
    out = cli(f"resume={bad}", f"run_dir={tmp_path / 'run'}", "logger=none", cwd=tmp_path)
    assert out.returncode == 2
    assert "checkpoint is corrupt" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert bad.read_bytes() == b"not a checkpoint"


def test_human_expected_policy_learns_in_her_believed_world(tmp_path: Path) -> None:
    from eps_torchrl.humans import BeliefMotion
    cfg = config(tmp_path, "world=human", "method=expected")
    assert isinstance(sac.build(cfg).run.collector.env.world.motion, BeliefMotion)
    result = sac.train_sac(cfg)
    assert result["method"] == "expected" and result["world"] == "human"
    assert set(result["believed_world"]) >= {"return_mean", "success_rate"}
    for name in ("expected_trajectories.pt", "expected_paths.png", "eval_trajectories.pt"):
        assert (tmp_path / name).is_file(), name
