"""Stacked SAC updates and lockstep groups: equal to the recipe's update, members independent,
a group of one equal to the run alone, exact resume, and clear errors for runs that cannot stack."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from helpers import REPO, load_recipe, tiny_config
from helpers import TINY_EPS as TINY
from tensordict import TensorDict

from eps_torchrl.envs import make_navigation
from eps_torchrl.training import SACUpdater, make_sac_loss
from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from eps_torchrl.training.group import GroupError, RunGroup
from eps_torchrl.training.phase_clock import PHASES
from eps_torchrl.training.stacked_sac import FusedSACUpdater, StackedSACError, StackedSACUpdater
from eps_torchrl.utils import cpu as cpu_module
from eps_torchrl.utils.cpu import native_bf16

sys.path.insert(0, str(REPO / "recipes"))  # stacked.py imports its sibling recipes, as run as a script
stacked = load_recipe("stacked")
eps = load_recipe("eps_sac")


def config(run_dir: Path, *overrides: str):
    return tiny_config("eps_sac", run_dir, *overrides)


def updater(seed: int, hidden: tuple[int, ...] = (32, 32)) -> SACUpdater:
    torch.manual_seed(seed)
    spec = make_navigation("d1").action_spec_unbatched
    return SACUpdater(make_sac_loss(2, spec, hidden=hidden, obs_range=(0.0, 7.0)))


def batch(seed: int, n: int = 64) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    obs = 7 * torch.rand(n, 2, generator=g)
    terminated = torch.rand(n, 1, generator=g) < 0.1
    return TensorDict({"observation": obs, "action": 2 * torch.rand(n, 2, generator=g) - 1,
                       "next": {"observation": obs + 0.1 * torch.randn(n, 2, generator=g),
                                "reward": torch.randn(n, 1, generator=g), "terminated": terminated,
                                "done": terminated}}, batch_size=[n])


def actor_weights(run: Path) -> dict[str, torch.Tensor]:
    state = load_checkpoint(run / "checkpoints" / "last.pt")["updater"]["loss"]
    return {k: v for k, v in state.items() if k.startswith("actor_network_params")}


# The stacked step's batched matmuls and TorchRL's linear layers are the same sums, but BLAS may
# pick another kernel for a [1, ...] bmm than for an mm: bit for bit on the Xeons here, while on
# an AMD EPYC the actor's last-layer weight gradient differs in its last bit. So the step is
# checked to float rounding (at most 6e-8 in a weight after 200 updates there).
ROUNDING = {"rtol": 1e-5, "atol": 1e-7}


def test_one_member_is_the_recipe_update_to_float_rounding() -> None:
    alone, member = updater(0), updater(0)
    stacked = StackedSACUpdater([member])
    for i in range(4):
        torch.manual_seed(100 + i)
        expected = alone(batch(i))
        torch.manual_seed(100 + i)
        torch.testing.assert_close(stacked([batch(i)])[0], expected, **ROUNDING)
    stacked.write_back(0, member)
    ours, theirs = alone.loss.state_dict(), member.loss.state_dict()
    for name in ours:
        torch.testing.assert_close(theirs[name], ours[name], **ROUNDING, msg=name)
    adam_a, adam_b = alone.optimizer.state_dict()["state"], member.optimizer.state_dict()["state"]
    for i in adam_a:
        torch.testing.assert_close(adam_b[i]["exp_avg_sq"], adam_a[i]["exp_avg_sq"], **ROUNDING)
        assert torch.equal(adam_a[i]["step"], adam_b[i]["step"])


def test_fused_adam_tracks_the_recipe_update_to_rounding() -> None:
    alone, member = updater(0), updater(0)
    stacked = StackedSACUpdater([member], fused_adam=True)
    assert stacked.optimizer.defaults["fused"] is True
    for i in range(4):
        torch.manual_seed(100 + i)
        expected = alone(batch(i))
        torch.manual_seed(100 + i)
        torch.testing.assert_close(stacked([batch(i)])[0], expected, rtol=1e-4, atol=1e-5)
    stacked.write_back(0, member)
    ours, theirs = alone.loss.state_dict(), member.loss.state_dict()
    for name in ours:
        torch.testing.assert_close(theirs[name], ours[name], rtol=1e-4, atol=1e-6)


def test_lone_stacked_updater_is_the_recipe_update_and_keeps_its_checkpoint_format() -> None:
    alone, inner = updater(0), updater(0)
    lone = FusedSACUpdater(inner, fused_adam=False)
    for i in range(3):
        torch.manual_seed(100 + i)
        expected = alone(batch(i))
        torch.manual_seed(100 + i)
        assert torch.equal(lone(batch(i)), expected)
    actor = inner.loss.actor_network  # the acting policy: stale until sync
    obs = TensorDict({"observation": torch.full((1, 2), 3.0)}, batch_size=[1])
    assert not torch.equal(actor(obs.clone())["loc"], alone.loss.actor_network(obs.clone())["loc"])
    lone.sync()
    assert torch.equal(actor(obs.clone())["loc"], alone.loss.actor_network(obs.clone())["loc"])
    state = lone.state_dict()  # the recipe's own format, Adam state included
    assert state.keys() == alone.state_dict().keys()
    again = FusedSACUpdater(updater(5), fused_adam=False)
    again.load_state_dict(state)
    torch.manual_seed(9)
    expected = alone(batch(9))
    torch.manual_seed(9)
    assert torch.equal(again(batch(9)), expected)


def test_a_member_does_not_feel_another_members_batch() -> None:
    def member0_after(second_batch: int) -> torch.Tensor:
        stacked = StackedSACUpdater([updater(0), updater(1)])
        torch.manual_seed(7)
        for i in range(3):
            stacked([batch(i), batch(second_batch + i)])
        return stacked.params["actor_network_params.module.0.module.0.mlp.0.weight"]

    a, b = member0_after(10), member0_after(20)
    assert torch.equal(a[0], b[0])
    assert not torch.equal(a[1], b[1])


def test_resumed_members_stack_with_their_adam_state() -> None:
    members = [updater(0), updater(1)]
    stacked = StackedSACUpdater(members)
    stacked([batch(0), batch(1)])
    for k, m in enumerate(members):
        stacked.write_back(k, m)
    again = StackedSACUpdater(members)
    for name, p in stacked.params.items():
        assert torch.equal(p, again.params[name])
        moments = stacked.optimizer.state[p]["exp_avg"]
        assert torch.equal(moments, again.optimizer.state[again.params[name]]["exp_avg"])


def test_unstackable_members_are_refused_by_name() -> None:
    with pytest.raises(StackedSACError, match=r"shapes .* across members"):
        StackedSACUpdater([updater(0), updater(1, hidden=(16, 16))])
    with pytest.raises(StackedSACError, match="updaters is empty"):
        StackedSACUpdater([])
    fast = updater(1)
    fast.optimizer.param_groups[0]["lr"] = 1e-3
    with pytest.raises(StackedSACError, match="Adam lr differs"):
        StackedSACUpdater([updater(0), fast])


@pytest.mark.parametrize("kind", [(), pytest.param(("oracle=true", "lam=3"), marks=pytest.mark.slow)],
                         ids=["learned", "oracle"])  # oracle: slow, the same path as learned
def test_a_group_of_one_is_the_run_alone(tmp_path: Path, kind: tuple[str, ...]) -> None:
    alone = eps.train_eps(config(tmp_path / "alone", "frames=400", "sac.updater=torchrl", *kind))
    group = RunGroup([eps.build(config(tmp_path / "member", "frames=400", *kind))],
                     tmp_path / "group.pt", presample=False, fused_adam=False)
    group.train()
    (member,) = group.finish()
    assert member["stacked_group"]["members"] == 1
    assert member["updates"] == alone["updates"]
    for key in ("return_mean", "explicability", "preference_accuracy"):  # oracle: no accuracy (None)
        assert member[key] == (None if alone[key] is None else pytest.approx(alone[key], rel=1e-4)), key
    a, b = actor_weights(tmp_path / "alone"), actor_weights(tmp_path / "member")
    for k in a:  # TorchRL's layers against the stacked bmm: to float rounding (ROUNDING above)
        torch.testing.assert_close(b[k], a[k], rtol=1e-4, atol=1e-6, msg=k)


@pytest.mark.parametrize("bf16", ["off", "on"])
def test_a_lone_stacked_run_is_a_default_group_of_one(tmp_path: Path, bf16: str) -> None:
    """``sac.updater=stacked`` (the default) alone trains as a group of one (presampled batches,
    fused Adam) does, bit for bit; the group replaces the member's own stacked step by its own.
    ``sac.bf16=on`` alone is a group of one with ``bf16=True``."""
    alone = eps.train_eps(config(tmp_path / "alone", "frames=400", f"sac.bf16={bf16}"))
    assert alone["sac_updater"] == "stacked" and alone["sac_bf16"] is (bf16 == "on")
    run = eps.build(config(tmp_path / "member", "frames=400"))
    group = RunGroup([run], tmp_path / "group.pt", bf16=bf16 == "on")  # UserWarnings: ignored in pyproject
    assert isinstance(run.run.updater, SACUpdater)
    group.train()
    (member,) = group.finish()
    for key in ("return_mean", "explicability", "preference_accuracy", "updates", "sac_updater", "sac_bf16"):
        assert member[key] == alone[key], key
    a, b = actor_weights(tmp_path / "alone"), actor_weights(tmp_path / "member")
    assert all(torch.equal(a[k], b[k]) for k in a)


def member(root: Path, name: str, *overrides: str):
    """A group member; once the group checkpoint exists, built with resume= its own last.pt (as
    recipes/stacked.py does), since its folder then holds a run."""
    last = root / name / "checkpoints" / "last.pt"
    resume = [f"resume={last}"] if (root / "group.pt").is_file() and last.is_file() else []
    return eps.build(config(root / name, *overrides, *resume))


def group_of_two(root: Path, frames: int) -> RunGroup:
    return RunGroup([member(root, "a", "lam=0.5", f"frames={frames}"),
                     member(root, "b", "lam=2", "seed=1", f"frames={frames}")], root / "group.pt")


def test_a_stopped_group_resumes_as_if_uninterrupted(tmp_path: Path) -> None:
    whole = group_of_two(tmp_path / "whole", 600)
    whole.train()
    half = group_of_two(tmp_path / "half", 300)
    half.train()
    assert load_checkpoint(tmp_path / "half" / "group.pt")["members"][0]["frames"] == 300
    resumed = group_of_two(tmp_path / "half", 600)
    resumed.train()
    for name in ("a", "b"):
        a, b = actor_weights(tmp_path / "whole" / name), actor_weights(tmp_path / "half" / name)
        assert all(torch.equal(a[k], b[k]) for k in a), name
    assert [t.frames for t in resumed.members] == [600, 600]
    # the members really differ (their own lam, seed and reward)
    a, b = actor_weights(tmp_path / "whole" / "a"), actor_weights(tmp_path / "whole" / "b")
    assert not all(torch.equal(a[k], b[k]) for k in a)


def test_a_group_records_where_its_time_went_and_keeps_it_across_a_resume(tmp_path: Path) -> None:
    """eval.json's ``stacked_group.phase_seconds`` splits the group's wall by phase (the SAC
    step, the floor the grid is measured against, among them); a resumed group adds to the
    checkpointed sums, and one resumed from a checkpoint without them says from which frame
    its split counts."""
    half = group_of_two(tmp_path, 300)
    half.train()
    saved = load_checkpoint(tmp_path / "group.pt")["phase_seconds"]
    assert set(saved) == set(PHASES) and saved["sac_step"] > 0 and saved["preferences"] > 0
    resumed = group_of_two(tmp_path, 600)
    resumed.train()
    result = resumed.finish()[0]["stacked_group"]
    split, wall = result["phase_seconds"], result["wall_seconds"]
    assert set(split) == {*PHASES, "other"} and result["phase_clock_from_frames"] == 0
    assert all(split[p] >= round(saved[p], 2) for p in PHASES) and split["sac_step"] > saved["sac_step"]
    assert sum(split.values()) == pytest.approx(wall, abs=0.5)  # the last checkpoint falls after the wall
    state = load_checkpoint(tmp_path / "group.pt")
    del state["phase_seconds"]  # as a group checkpoint written before groups kept a clock
    save_checkpoint(state, tmp_path / "group.pt")
    old = group_of_two(tmp_path, 900)
    old.train()
    assert old.finish()[0]["stacked_group"]["phase_clock_from_frames"] == 600
    with pytest.raises(ValueError, match="phase='fits' is not allowed"):
        with old.clock("fits"):
            pass


def test_a_group_resumes_when_its_folders_are_named_another_way(tmp_path: Path, monkeypatch) -> None:
    group_of_two(tmp_path / "g", 300).train()
    monkeypatch.chdir(tmp_path)  # the same folders, now relative
    again = group_of_two(Path("g"), 600)
    again.train()
    assert [t.frames for t in again.members] == [600, 600]
    assert [str(t.run_dir) for t in again.members] == ["g/a", "g/b"]
    other = RunGroup([eps.build(config(Path("elsewhere"), "frames=600"))],
                     Path("g") / "group.pt")
    with pytest.raises(CheckpointError, match="holds runs"):
        other.train()


def test_runs_with_different_schedules_or_one_run_dir_are_refused(tmp_path: Path) -> None:
    a = eps.build(config(tmp_path / "a"))
    b = eps.build(config(tmp_path / "b", "eval.every=300"))
    with pytest.raises(GroupError, match="eval_every=300 .* eval_every=200"):
        RunGroup([a, b], tmp_path / "g.pt")
    c = eps.build(config(tmp_path / "a", "lam=2"))
    with pytest.raises(GroupError, match="share a run_dir"):
        RunGroup([a, c], tmp_path / "g.pt")


def test_the_cli_trains_a_group_and_names_bad_input(tmp_path: Path, capsys) -> None:
    cmd = [sys.executable, str(REPO / "recipes" / "stacked.py"), "eps_sac", "--bf16",
           "--member", f"lam=0 run_dir={tmp_path / 'l0'}", "--member", f"lam=1 run_dir={tmp_path / 'l1'}",
           "--", *TINY, "frames=200", "collect.init_random_frames=100"]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "eps d1 lam 1.0 seed 0" in done.stdout
    result = json.loads((tmp_path / "l1" / "eval.json").read_text())
    assert result["lam"] == 1.0 and result["stacked_group"]["members"] == 2
    # the bare --bf16 is auto: bf16 only where this CPU has bf16 instructions
    assert result["stacked_group"]["bf16"] is native_bf16()
    assert f"bf16 auto: {'bf16' if native_bf16() else 'fp32'}" in done.stdout
    assert result["peak_rss_mb"] > 50  # MiB, the group process's
    # bad input, through the same main() in this process (a CLI call costs seconds of imports)
    argv = cmd[2:]
    for extra, message in (("resume=x.pt", "resume='x.pt'"), ("human=web", "human='web' in a stacked group"),
                           ("lamda=2", "lamda"), ("sac.bf16=on", "sac.bf16='on' on a member")):
        assert stacked.main([*argv, extra]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
    with pytest.raises(SystemExit) as bad_mode:
        stacked.main(["eps_sac", "--bf16", "maybe", *argv[2:]])
    err = capsys.readouterr().err
    assert bad_mode.value.code == 2 and "'maybe'" in err and "'auto', 'on', 'off'" in err


def test_presampling_draws_n_full_batches_from_the_buffer_in_one_call() -> None:
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from eps_torchrl.training.group import sample_batches

    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=8)
    buffer.extend(TensorDict({"observation": torch.arange(50.0).unsqueeze(-1)}, batch_size=[50]))
    torch.manual_seed(0)
    drawn = sample_batches(buffer, 5)
    assert len(drawn) == 5 and all(b.batch_size == torch.Size([8]) for b in drawn)
    values = torch.cat([b["observation"] for b in drawn]).flatten()
    assert ((values >= 0) & (values < 50)).all() and len(values.unique()) > 8  # not one batch repeated


@pytest.mark.slow  # W&B per member, end to end
def test_a_sac_group_logs_each_member_to_its_own_wandb_run(tmp_path: Path) -> None:
    """W&B finishes a process's run when another starts unless told not to: each member keeps its own."""
    sac_tiny = [o for o in TINY if not o.startswith("preferences.")]
    cmd = [sys.executable, str(REPO / "recipes" / "stacked.py"), "sac",
           "--member", f"seed=0 run_dir={tmp_path / 's0'}", "--member", f"seed=1 run_dir={tmp_path / 's1'}",
           "--", *sac_tiny, "frames=400", "logger=wandb"]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    for seed in (0, 1):
        assert json.loads((tmp_path / f"s{seed}" / "eval.json").read_text())["seed"] == seed
        (run,) = (tmp_path / f"s{seed}" / "wandb").glob("offline-run-*")
        assert list(run.glob("*.wandb"))


def test_bf16_on_a_cpu_without_bf16_instructions_warns(tmp_path: Path, monkeypatch) -> None:
    run = eps.build(config(tmp_path / "a"))
    monkeypatch.setattr(cpu_module, "native_bf16", lambda: False)
    with pytest.warns(UserWarning, match="without bf16 instructions"):
        RunGroup([run], tmp_path / "g.pt", bf16=True)
    monkeypatch.setattr(cpu_module, "native_bf16", lambda: True)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        RunGroup([run], tmp_path / "g.pt", bf16=True)
        RunGroup([run], tmp_path / "g.pt", bf16=False)
    assert not [w for w in seen if "bf16" in str(w.message)]
