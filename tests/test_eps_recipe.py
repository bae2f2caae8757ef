"""The EPS recipe end to end on tiny budgets: outputs, oracle mode, exact resume, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from helpers import load_recipe, preference_parts, shaped_sample, tiny_config

from eps_torchrl.preferences import PreferenceDataset
from eps_torchrl.training.checkpoint import CheckpointError, restore_replay_buffer
from eps_torchrl.training.config import resolved_bound
from eps_torchrl.training.trained import load_trained_preferences
from eps_torchrl.transforms.reshaped_reward import SURROGATE

eps = load_recipe("eps_sac")


def config(run_dir: Path, *overrides: str):
    return tiny_config("eps_sac", run_dir, *overrides)


def test_tiny_eps_run_writes_the_contract_and_its_preferences(tmp_path: Path) -> None:
    result = eps.train_eps(config(tmp_path))
    saved = json.loads((tmp_path / "eval.json").read_text())
    assert saved == result
    assert saved["method"] == "eps" and saved["lam"] == 1.0 and saved["queries"] == 40
    assert saved["bound"] == "task_reward" and saved["bound_steps"] == "nonterminal"  # auto, R_H = r_A
    for key in ("return_mean", "success_rate", "explicability", "preference_accuracy"):
        assert key in saved
    assert 0.0 <= saved["preference_accuracy"] <= 1.0
    assert 0.0 <= saved["preference_accuracy_her_scores"] <= 1.0  # how often her own scores predict her
    data = PreferenceDataset.load(tmp_path / "preferences.npz")
    assert len(data) == 40 and data.segment_length == 5 and data.annotators == ["d1-default"]
    assert (tmp_path / "paths.png").is_file()


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    """A learned and an oracle EPS run of 400 frames, trained once for the tests that only read them."""
    root = tmp_path_factory.mktemp("eps400")
    return {name: (root / name, eps.train_eps(config(root / name, "frames=400", *extra)))
            for name, extra in (("learned", ()), ("oracle", ("oracle=true",)))}


def test_unbiased_human_and_labeler_settings_from_the_command_line(tmp_path: Path) -> None:
    result = eps.train_eps(config(tmp_path, "human=unbiased", "human.mistake_rate=0.2", "frames=400"))
    assert result["human"] == "unbiased" and result["queries"] == 40


def test_preferences_bf16_fits_in_bf16_and_a_checkpoint_resumes_either_way(tmp_path: Path, finished) -> None:
    bf16 = eps.train_eps(config(tmp_path / "bf16", "frames=400", "preferences.bf16=on"))
    assert bf16["preferences_bf16"] is True and bf16["queries"] == 40
    assert 0.0 <= bf16["preference_accuracy"] <= 1.0
    fp32_dir, fp32 = finished["learned"]
    assert fp32["preferences_bf16"] is False
    hooks = {name: torch.load(run / "checkpoints" / "last.pt", weights_only=False)["preferences"]
             for name, run in (("bf16", tmp_path / "bf16"), ("fp32", fp32_dir))}
    weights = [next(v for k, v in hooks[name]["reward"].items() if k.endswith("weight"))
               for name in ("bf16", "fp32")]
    assert weights[0].shape == weights[1].shape and not torch.equal(*weights)  # bf16 reached the fit
    # preferences.bf16 is how the fits compute, like sac.bf16: the checkpoint resumes in fp32
    last = tmp_path / "bf16" / "checkpoints" / "last.pt"
    resumed = eps.train_eps(config(tmp_path / "bf16", f"resume={last}"))
    assert resumed["preferences_bf16"] is False and resumed["frames"] == 600


def test_oracle_mode_learns_nothing_and_reports_no_accuracy(finished) -> None:
    run, result = finished["oracle"]
    assert result["oracle"] is True and result["queries"] == 0
    assert result["preference_accuracy"] is None and result["preference_accuracy_her_scores"] is None
    assert not (run / "preferences.npz").exists()


def test_the_oracle_gives_a_transition_one_u_on_every_sample(tmp_path: Path) -> None:
    """The oracle's Monte-Carlo ``u_H`` is drawn once per transition, when it is stored, so every
    sample of a transition gets the same ``r~`` (not a new draw per sample)."""
    cfg = config(tmp_path, "oracle=true")
    parts = preference_parts(cfg)
    torch.manual_seed(0)
    parts.buffer.extend(parts.domain.make_env(4, 0).rollout(30, break_when_any_done=False))
    assert parts.buffer.storage.shape == (30, 4)  # [time, env], as a run stores it
    parts.shaping.refit(parts.learner.raw.sample(64))
    rewards = {}
    for seed in range(3):
        torch.manual_seed(seed)
        sample = parts.buffer.sample(64)
        for index, reward in zip(sample["index"].tolist(), sample["next", "reward"].reshape(-1).tolist(),
                                 strict=True):
            rewards.setdefault(tuple(index), set()).add(reward)
    assert len(rewards) > 64 and all(len(found) == 1 for found in rewards.values())
    storage = parts.buffer.storage
    data = storage[: storage.shape[0]].reshape(-1)
    exact = parts.learner.labeler.oracle_surrogate(data["observation"], data["action"], samples=8192)
    assert (data[SURROGATE] - exact).abs().max() < 1.0  # 1,024 draws: near the exact value


def test_a_finished_run_rebuilds_its_learned_preference_model(tmp_path: Path, finished) -> None:
    learned, oracle = finished["learned"][0], finished["oracle"][0]
    trained = load_trained_preferences(learned)
    saved = torch.load(learned / "checkpoints" / "last.pt", weights_only=False)["preferences"]
    for key, value in saved["reward"].items():
        assert torch.equal(trained.model.reward.state_dict()[key], value), key
    pairs, labels = PreferenceDataset.load(learned / "preferences.npz").trainable()
    with torch.no_grad():
        logits = trained.logits(pairs)
    assert logits.shape[0] == labels.shape[0] and torch.isfinite(logits).all()
    with pytest.raises(CheckpointError, match="learned no preference model"):
        load_trained_preferences(oracle)
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        load_trained_preferences(tmp_path / "missing")


def test_eps_resume_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    full = eps.train_eps(config(tmp_path / "full"))
    half = tmp_path / "half"
    eps.train_eps(config(half, "frames=300"))
    resumed = eps.train_eps(config(half, f"resume={half / 'checkpoints' / 'last.pt'}"))
    for key in ("frames", "updates", "queries", "return_mean", "explicability",
                "preference_accuracy"):
        assert resumed[key] == full[key], key
    a = torch.load(tmp_path / "full" / "checkpoints" / "last.pt", weights_only=False)
    b = torch.load(half / "checkpoints" / "last.pt", weights_only=False)
    for key, value in a["preferences"]["reward"].items():
        assert torch.equal(value, b["preferences"]["reward"][key]), key


def test_the_stored_u_follows_u_hat_and_an_older_buffer_gets_it_on_resume(tmp_path: Path) -> None:
    """Each stored transition's ``u`` is the final ``u^_H``'s (refreshed after every fit); a
    checkpoint whose buffer predates the stored ``u`` gets it computed when it resumes."""
    once = "preferences.queries=20"  # one fit, at frame 200: the resumed frames refit nothing
    cfg = config(tmp_path / "check", once)
    parts = preference_parts(cfg)

    def stored_and_expected(state: dict) -> tuple[torch.Tensor, torch.Tensor]:
        parts.learner.model.reward.load_state_dict(state["preferences"]["reward"])
        storage = restore_replay_buffer(state).storage
        data = storage[: storage.shape[0]].reshape(-1)
        return data[SURROGATE], parts.shaping.surrogate_u(data)

    eps.train_eps(config(tmp_path / "run", "frames=300", once))
    path = tmp_path / "run" / "checkpoints" / "last.pt"
    state = torch.load(path, weights_only=False)
    torch.testing.assert_close(*stored_and_expected(state))
    # An older checkpoint: no stored u. Resuming fills it in from the restored u^_H.
    del state["buffer"]["_storage"]["_storage"][SURROGATE]
    older = tmp_path / "older.pt"
    torch.save(state, older)
    # a checkpoint from outside the folder replaces the run there: it needs overwrite=true
    eps.train_eps(config(tmp_path / "run", "frames=400", once, f"resume={older}", "overwrite=true"))
    torch.testing.assert_close(*stored_and_expected(torch.load(path, weights_only=False)))


@pytest.mark.parametrize(
    "override, message",
    [("lam=-1", "lam=-1.0 is not allowed; allowed: lambda >= 0"),
     ("human.kind=expert", "human.kind='expert' is not allowed"),
     ("human.beta=0", "human.beta=0.0 must be > 0"),
     ("preferences.selector=best", "preferences.selector='best' is not allowed"),
     ("preferences.model=gpt", "preferences.model='gpt' is not allowed"),
     ("preferences.normalizer=std",
      "preferences.normalizer='std' is not allowed; allowed: ['shift', 'affine', 'center']"),
     ("preferences.normalizer_steps=last",
      "preferences.normalizer_steps='last' is not allowed; allowed: ['nonterminal', 'all']"),
     ("compare.sac_run=/nonexistent", "compare.sac_run='/nonexistent' is not allowed"),
     ("preferences.pessimism=1", "preferences.pessimism > 0 needs preferences.members >= 2"),
     ("preferences.bound=human",
      "preferences.bound='human' is not allowed; allowed: ['auto', 'none', 'task_reward']"),
     ("preferences.bound_steps=first",
      "preferences.bound_steps='first' is not allowed; allowed: ['nonterminal', 'all']"),
     ("preferences.bf16=fast", "preferences.bf16='fast' is not allowed; allowed: ['auto', 'on', 'off']"),
     ("oracle=true preferences.bf16=on",
      "preferences.bf16='on' is not allowed with oracle=true (the oracle fits nothing)")],
)
def test_bad_preference_config(tmp_path: Path, override: str, message: str) -> None:
    with pytest.raises(ValueError) as err:
        eps.train_eps(config(tmp_path, *override.split()))
    assert message in str(err.value)


def test_the_task_reward_bound_reaches_the_sampled_reward(tmp_path: Path) -> None:
    """With ``preferences.bound=task_reward`` a sampled batch's reward is
    ``r_A + lam * min(u_norm, r_A)`` on the steps that go on, never above ``(1 + lam) r_A``;
    ``preferences.bound_steps`` reaches the transform (its effect on episode-ending steps is
    tested on the transform itself, as a few random steps seldom end an episode)."""
    for steps in ("nonterminal", "all"):
        cfg = config(tmp_path / steps, "lam=2.0", "preferences.bound=task_reward",
                     f"preferences.bound_steps={steps}")
        assert preference_parts(cfg).shaping.bound_steps == steps
        sample, u = shaped_sample(cfg)
        task = sample["next", "task_reward"].squeeze(-1)
        assert not sample["next", "terminated"].any()
        assert (u > task).any() and (u < task).any()  # the bound acts on some steps, not all
        torch.testing.assert_close(sample["next", "reward"].squeeze(-1), task + 2.0 * torch.minimum(u, task))


@pytest.mark.parametrize(
    ("overrides", "bound"),
    [((), "task_reward"), (("human=unbiased",), "task_reward"), (("domain=d3", "lam=3.0"), "task_reward"),
     (("oracle=true",), "none"), (("human=web",), "none"), (("human=web_async",), "none"),
     (("preferences.bound=none",), "none"), (("oracle=true", "preferences.bound=task_reward"), "task_reward")],
)
def test_the_automatic_bound_is_on_where_r_h_is_r_a(tmp_path: Path, overrides: tuple[str, ...],
                                                     bound: str) -> None:
    """``preferences.bound=auto`` (the default) caps learned EPS labelled by a synthetic human of a
    navigation domain (footnote 1: ``R_H = r_A``); not the oracle, nor people; a chosen value stays."""
    assert resolved_bound(config(tmp_path, *overrides)) == bound


def test_eps_on_a_layout_of_your_own_with_her_belief_from_the_config(tmp_path: Path) -> None:
    """A layout the package does not ship runs EPS with human.belief given in the config; without
    it the run is refused before training, naming what to pass."""
    layout = {"name": "mine", "size": 6, "start": [1, 1], "goal": {"x": [4, 4], "y": [4, 4]},
              "terrain": [{"name": "mud", "x": [2, 3], "y": [1, 4]}]}
    with pytest.raises(ValueError, match="no default human for domain 'mine'; allowed: pass her belief"):
        eps.train_eps(tiny_config("eps_sac", tmp_path / "none", "frames=400", domain=layout))
    assert not (tmp_path / "none" / "checkpoints").exists()
    result = eps.train_eps(tiny_config("eps_sac", tmp_path / "mud", "frames=400",
                                       "human.belief={terrain: {mud: {speed_factor: 0.1, noise: 0.2}}}",
                                       domain=layout))
    assert result["domain"] == "mine" and result["measured_with"] == "mine-default" and result["queries"] == 40
    last = tmp_path / "mud" / "checkpoints" / "last.pt"
    with pytest.raises(CheckpointError, match=r"checkpoint has human.belief=.* but this run has human.belief="):
        eps.train_eps(tiny_config("eps_sac", tmp_path / "mud", "frames=600", f"resume={last}",
                                  "human.belief={terrain: {mud: {noise: 0.5}}}", domain=layout))
