"""Property-based checks: any input is either accepted and valid, or refused in one line.

Layouts, her belief, preference datasets (save then load is the identity; a corrupt file is
refused, never read as other data), labelling requests and config values, drawn by hypothesis
with a fixed seed (``derandomize``) so a failure repeats.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from helpers import recipe_config, rollout_pairs
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from eps_torchrl.envs import Layout, LayoutError
from eps_torchrl.humans import make_human
from eps_torchrl.labelling import LabelError, LabelStore, navigation_clips
from eps_torchrl.preferences import PreferenceDataset
from eps_torchrl.preferences.dataset import PreferenceDataError
from eps_torchrl.training.config import ConfigError, validate

SETTINGS = settings(derandomize=True, deadline=None, max_examples=150,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

numbers = st.one_of(st.integers(-3, 12), st.floats(allow_nan=True, allow_infinity=True), st.just(0.5))
anything = st.one_of(numbers, st.none(), st.booleans(), st.text(max_size=5),
                     st.lists(st.integers(-2, 9), max_size=3))
cells = st.lists(st.integers(-1, 8), min_size=2, max_size=2)
region = st.fixed_dictionaries({"x": cells, "y": cells})
terrain = st.fixed_dictionaries({"name": st.sampled_from(["ice", "sand", "mud"]), "x": cells, "y": cells},
                                optional={"speed_factor": numbers, "noise": numbers})


def one_line(err: BaseException) -> bool:
    return "\n" not in str(err) and len(str(err)) > 0


@st.composite
def layouts(draw) -> dict:
    data = {"name": "drawn", "size": draw(st.one_of(st.integers(2, 9), numbers)), "start": draw(cells),
            "goal": draw(region)}
    optional = {"pit": region, "walls": st.lists(region, max_size=2), "terrain": st.lists(terrain, max_size=2),
                "floor": st.fixed_dictionaries({}, optional={"speed_factor": numbers, "noise": numbers}),
                "v_max": numbers, "horizon": numbers, "start_noise": numbers, "progress_scale": numbers,
                "living_reward": numbers, "goal_reward": numbers, "pit_reward": numbers, "colour": anything}
    for key, strategy in optional.items():
        if draw(st.booleans()):
            data[key] = draw(strategy)
    return data


@SETTINGS
@given(layouts())
def test_a_layout_is_valid_or_refused_in_one_line(data: dict) -> None:
    try:
        layout = Layout.from_dict(data)
    except LayoutError as err:
        assert one_line(err), err
        return
    speed, noise = layout.terrain_grids()
    assert torch.isfinite(speed).all() and (speed > 0).all()
    assert torch.isfinite(noise).all() and (noise > 0).all()
    assert math.isfinite(layout.v_max) and layout.v_max > 0 and layout.horizon >= 1
    assert all(math.isfinite(v) for v in (layout.goal_reward, layout.pit_reward, layout.living_reward,
                                          layout.progress_scale, layout.start_noise))


beliefs = st.fixed_dictionaries({}, optional={
    "terrain": st.dictionaries(st.sampled_from(["ice", "sand", "floor", "lava"]),
                               st.dictionaries(st.sampled_from(["speed_factor", "noise", "colour"]), anything,
                                               max_size=2), max_size=2),
    "pit_fear": st.fixed_dictionaries({}, optional={"amplitude": numbers, "length": numbers, "x": anything}),
    "extra": anything})


@SETTINGS
@given(beliefs)
def test_her_belief_is_valid_or_refused_in_one_line(belief: dict) -> None:
    try:
        her = make_human("d3", belief=belief)
    except (ValueError, TypeError) as err:
        assert isinstance(err, ValueError) and one_line(err), repr(err)
        return
    motion = her.belief
    assert torch.isfinite(motion.speed_factor).all() and (motion.speed_factor > 0).all()
    assert torch.isfinite(motion.noise).all() and (motion.noise > 0).all()
    fear = getattr(motion, "pit_fear_amplitude", 0.0)  # an empty belief is the true motion
    assert math.isfinite(fear) and fear >= 0


PAIRS = rollout_pairs(6)
labels = st.sampled_from([1.0, 0.0, 0.5, math.nan])


@st.composite
def datasets(draw) -> PreferenceDataset:
    out = PreferenceDataset()
    for _ in range(draw(st.integers(1, 3))):
        n = draw(st.integers(1, 3))
        start = draw(st.integers(0, PAIRS.shape[0] - n))
        picked = torch.tensor([draw(labels) for _ in range(n)])
        who = draw(st.text(st.characters(min_codepoint=32, max_codepoint=0x2FFF), min_size=1, max_size=12))
        out.append(PAIRS[start:start + n], picked, who, skipped=picked.isnan(),
                   when=draw(st.floats(0, 1e9)))
    return out


@SETTINGS
@given(datasets(), st.data())
def test_a_dataset_reloads_exactly_and_a_corrupt_one_is_refused(tmp_path: Path, dataset: PreferenceDataset,
                                                                data: st.DataObject) -> None:
    path = dataset.save(tmp_path / "prefs.npz")
    assert PreferenceDataset.load(path).equals(dataset)
    blob = bytearray(path.read_bytes())
    if data.draw(st.booleans(), label="truncate"):
        blob = blob[:data.draw(st.integers(0, len(blob) - 1), label="keep")]
    else:
        for at in data.draw(st.lists(st.integers(0, len(blob) - 1), min_size=1, max_size=4), label="flip"):
            blob[at] ^= 0xFF
    path.write_bytes(bytes(blob))
    try:
        loaded = PreferenceDataset.load(path)
    except PreferenceDataError as err:
        assert one_line(err), err
        return
    assert loaded.equals(dataset)  # a flipped byte nothing reads (zip padding): the same data, never other data


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> LabelStore:
    store = LabelStore(tmp_path_factory.mktemp("labels") / "labels.sqlite", answers_per_pair=2)
    pairs = rollout_pairs(4)
    store.add_pairs(pairs, navigation_clips(pairs, 7))
    return store


scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(), st.text(max_size=80),
                    st.sampled_from(["left", "right", "equal", "cant_tell"]))
json_values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(st.text(max_size=5), inner, max_size=3), max_leaves=6)


@SETTINGS
@given(pair_id=st.one_of(st.integers(-3, 6), json_values),
       who=st.one_of(st.sampled_from(["ann", "bob"]), json_values), choice=json_values)
def test_an_answer_is_stored_or_refused_with_a_4xx(store: LabelStore, pair_id, who, choice) -> None:
    before = len(store.answers())
    try:
        answer = store.answer(pair_id, who, choice)
    except LabelError as err:
        assert 400 <= err.status < 500 and one_line(err), err
        assert len(store.answers()) == before
        return
    assert answer.choice == choice and isinstance(pair_id, int) and 1 <= pair_id <= 4
    per_pair = [a for a in store.answers() if a.pair_id == pair_id]
    assert len(per_pair) <= 2  # answers_per_pair holds whatever arrives


KEYS = {"seed": st.integers(-5, 2**33), "frames": st.integers(-100, 10_000), "lam": numbers,
        "sac.lr": numbers, "sac.gamma": numbers, "sac.batch_size": st.integers(-5, 600),
        "collect.num_envs": st.integers(-2, 9), "collect.exploring_starts": numbers,
        "preferences.segment_length": st.integers(-2, 30), "preferences.reward_lr": numbers,
        "preferences.selector": st.sampled_from(["entropy", "uniform", "disagreement", "best"]),
        "human.beta": numbers, "human.mistake_rate": numbers, "eval.episodes": st.integers(-2, 20)}


@pytest.fixture(scope="module")
def base_config(tmp_path_factory: pytest.TempPathFactory):
    return recipe_config("eps_sac", tmp_path_factory.mktemp("cfg") / "run", "logger=none")


@SETTINGS
@given(st.dictionaries(st.sampled_from(sorted(KEYS)), st.none(), min_size=1, max_size=3), st.data())
def test_config_values_are_valid_or_refused_in_one_line(base_config, keys: dict, data: st.DataObject) -> None:
    cfg = base_config.copy()
    try:
        for key in keys:
            OmegaConf.update(cfg, key, data.draw(KEYS[key], label=key), merge=False)
    except OmegaConfBaseException:
        return  # the schema's own type check (hydra reports these before a recipe starts)
    try:
        validate(cfg)
    except ConfigError as err:
        assert one_line(err), err
        return
    assert 0 <= cfg.seed < 2**32 and cfg.frames > 0 and math.isfinite(cfg.lam) and cfg.lam >= 0
    assert math.isfinite(cfg.sac.lr) and cfg.sac.lr > 0 and 0 < cfg.sac.gamma <= 1
