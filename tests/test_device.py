"""Device handling: the code a run executes every step makes its tensors on its inputs' device,
never on torch's default one.

A GPU run breaks wherever a tensor is made without a device: it lands on the CPU beside CUDA
data. No GPU is needed to find those places. These tests run the per-step code with torch's
default device set to ``meta``. Anything made without a device lands there and clashes at once
with the CPU data, and the error names the line. The parts are built before the check,
because construction makes CPU tables on purpose and moves them with ``.to``.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch
from helpers import preference_parts, rollout_pairs, tiny_config

from eps_torchrl.envs import make_navigation
from eps_torchrl.evaluation.rollouts import run_episodes


def on_default_meta(fn: Callable[[], object]) -> object:
    """Runs ``fn`` with torch's default device set to ``meta``."""
    with torch.device("meta"):
        return fn()


@pytest.fixture(scope="module")
def parts(tmp_path_factory: pytest.TempPathFactory):
    """A tiny EPS run's parts, its buffer holding 4 x 50 seeded random steps."""
    cfg = tiny_config("eps_sac", tmp_path_factory.mktemp("device") / "run")
    parts = preference_parts(cfg)
    env = parts.domain.make_env(4, 0)
    torch.manual_seed(0)
    parts.buffer.extend(env.rollout(50, break_when_any_done=False))
    return parts


def test_the_check_catches_a_tensor_made_without_a_device() -> None:
    data = torch.ones(3, device="cpu")
    with pytest.raises((RuntimeError, NotImplementedError)):
        on_default_meta(lambda: torch.arange(3) + data)
    made_right = on_default_meta(lambda: torch.arange(3, device=data.device) + data)
    assert torch.equal(made_right, data + torch.arange(3))


def test_the_preference_pipeline_never_uses_the_default_device(parts) -> None:
    learner, shaping = parts.learner, parts.shaping
    sample = parts.buffer.sample(32)
    pairs = rollout_pairs(4, 5)
    her = parts.domain.human("default", 1)
    asked = learner.asked
    on_default_meta(lambda: shaping.shaped_reward(sample))  # the reshaped reward of a sampled batch
    on_default_meta(lambda: shaping.refit(learner.raw.sample(64)))  # the normaliser's refit
    answers = on_default_meta(lambda: learner.labeler.answer(pairs))  # her answers
    assert len(answers) == 4 and answers.labels.device.type == "cpu"  # a CPU store, saved as .npz
    on_default_meta(lambda: learner.query_and_fit(600))  # a query round: select, ask, fit u^_H
    assert learner.asked > asked and learner.model.fitted
    on_default_meta(lambda: learner.step(sample.clone(), 800))  # T^_A's fit and the refresh
    accuracy = on_default_meta(lambda: learner.held_out_accuracy(her, 8))
    assert 0.0 <= accuracy["preference_accuracy"] <= 1.0


def test_the_sac_side_and_the_env_never_use_the_default_device(parts) -> None:
    run = parts.built.run
    metrics = on_default_meta(lambda: run.update(2))  # two buffer samples, two stacked SAC steps
    assert set(metrics) and all(isinstance(v, float) for v in metrics.values())
    env = make_navigation("d2", batch_size=16, seed=0, exploring_starts=0.5)
    state = {"td": env.reset()}
    actions = torch.rand(60, 16, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1

    def steps() -> None:
        for action in actions:  # 60 steps: long enough for resets
            state["td"]["action"] = action
            _, state["td"] = env.step_and_maybe_reset(state["td"])
    on_default_meta(steps)
    assert state["td"]["step_count"].max() < 60  # some envs were reset on the way


def test_her_measures_and_the_exact_u_h_never_use_the_default_device(parts) -> None:
    episodes = run_episodes(parts.domain.make_eval_env(4, 0), parts.built.run.policy, 30)
    assert episodes.device.type == "cpu"  # measured where she lives, whatever device ran them
    her = parts.domain.human("default", 0)
    measures = on_default_meta(lambda: parts.domain.episode_measures(episodes))
    assert set(measures)
    on_default_meta(lambda: her.segment_scores(episodes))
    sample = parts.buffer.sample(16)
    u = on_default_meta(lambda: her.oracle_surrogate(sample["observation"], sample["action"], samples=8))
    assert u.shape == sample.shape and u.device == sample.device


def test_a_resumed_buffer_goes_back_onto_its_storages_device() -> None:
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage

    from eps_torchrl.training.collector_state import storage_on_its_device

    saved = LazyTensorStorage(8)
    saved.set(range(8), TensorDict({"x": torch.arange(16.0).reshape(8, 2)}, batch_size=[8]))
    resumed = LazyTensorStorage(8, device="meta")  # a GPU's storage, as far as this test goes
    resumed.load_state_dict(saved.state_dict())  # what a resume does with a checkpoint on the CPU
    storage_on_its_device(resumed)
    assert resumed.get(range(8))["x"].device.type == "meta"
