"""Layout validation: every bad layout fails with a message naming the value."""

from __future__ import annotations

import copy

import pytest
import yaml

from eps_torchrl.envs import Layout, LayoutError, available_domains, load_layout
from eps_torchrl.envs.domains import domain_dir
from eps_torchrl.envs.layout import GOAL, PIT, WALL


def d1() -> dict:
    return yaml.safe_load((domain_dir() / "d1.yaml").read_text())


def test_shipped_domains_load() -> None:
    assert available_domains() == ["d1", "d2", "d3", "d4"]
    for name in available_domains():
        layout = load_layout(name)
        grid = layout.cell_grid()
        assert (grid[0, :] == WALL).all() and (grid[:, -1] == WALL).all()
        assert layout.name == name


def test_d1_geometry_matches_design() -> None:
    grid = load_layout("d1").cell_grid()
    assert grid[5, 5] == GOAL
    assert all(grid[x, y] == PIT for x in range(2, 5) for y in range(4, 6))
    d3 = load_layout("d3")
    g3 = d3.cell_grid()
    assert g3[5, 5] == PIT and g3[5, 1] == GOAL
    assert all(g3[x, y] == WALL for x in range(2, 5) for y in range(2, 4))
    names = d3.terrain_name_grid()
    assert names[3][4] == "ice" and names[1][2] == "sand" and names[3][1] == "sand"


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(start=[0, 3]), "start=[0, 3] is in a wall"),
        (lambda d: d.update(start=[3, 4]), "is in the pit"),
        (lambda d: d.update(goal={"x": [4, 5], "y": [5, 5]}), "goal and pit overlap"),
        (lambda d: d.update(pit={"x": [2, 7], "y": [4, 5]}), "pit.x=[2, 7] is off the grid"),
        (lambda d: d.update(terrain=[{"name": "ice", "x": [1, 9], "y": [1, 1]}]), "off the grid"),
        (lambda d: d.update(colour="red"), "unknown key(s) ['colour']"),
        (lambda d: d.update(v_max=0), "v_max=0.0 must be > 0"),
        (lambda d: d.update(floor={"noise": -1}), "floor.noise=-1.0 must be > 0"),
        (lambda d: d.update(terrain=[{"name": "sand", "x": [1, 1], "y": [1, 1], "speed_factor": 0}]),
         "speed_factor=0.0 must be > 0"),
        (lambda d: d.update(horizon=2.5), "horizon=2.5 must be an integer"),
        (lambda d: d.pop("goal"), "missing required key 'goal'"),
    ],
)
def test_bad_layouts_name_the_value(edit, message: str) -> None:
    data = copy.deepcopy(d1())
    edit(data)
    with pytest.raises(LayoutError) as err:
        Layout.from_dict(data)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_domain_lists_the_allowed_ones() -> None:
    with pytest.raises(LayoutError, match=r"unknown domain 'd9'; allowed: \['d1', 'd2', 'd3', 'd4'\]"):
        load_layout("d9")


def test_layout_file_errors(tmp_path) -> None:
    with pytest.raises(LayoutError, match="does not exist"):
        load_layout(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("size: [\n")
    with pytest.raises(LayoutError, match="not valid yaml"):
        load_layout(bad)


def test_every_terrain_is_drawn_in_a_colour_of_its_own() -> None:
    """A user's own terrain names get a colour, not the floor's white (ice and sand keep theirs)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_hex

    from eps_torchrl.evaluation.plots import draw_domain, terrain_colours

    layout = Layout.from_dict({
        "name": "mine", "size": 6, "start": [1, 1], "goal": {"x": [4, 4], "y": [4, 4]},
        "terrain": [{"name": "mud", "x": [2, 2], "y": [1, 4]}, {"name": "grass", "x": [3, 3], "y": [1, 2]},
                    {"name": "ice", "x": [3, 3], "y": [3, 3]}]})
    colours = terrain_colours(layout)
    assert colours["floor"] == "white" and colours["ice"] == "#9fd3f0"
    assert len({colours["floor"], colours["mud"], colours["grass"], colours["ice"]}) == 4
    fig, ax = plt.subplots()
    draw_domain(layout, ax)
    faces = {tuple(p.get_xy()): to_hex(p.get_facecolor()) for p in ax.patches}
    plt.close(fig)
    assert faces[(2, 3)] == colours["mud"] and faces[(3, 1)] == colours["grass"] and faces[(1, 2)] == "#ffffff"


def test_the_domain_overview_shows_her_belief_against_the_truth() -> None:
    """D3's picture reads her belief: ice far noisier than its true 0.05, sand 10x the true speed."""
    from eps_torchrl.envs.domain import load_domain
    from eps_torchrl.envs.motion import TerrainMotion
    from eps_torchrl.evaluation.plots import motion_grids

    d3 = load_domain("d3")
    her_spread, her_speed = motion_grids(d3.believed_motion(), d3.layout, per_cell=2)
    true_spread, true_speed = motion_grids(TerrainMotion(d3.layout), d3.layout, per_cell=2)
    ice, sand = (1 * 2, 4 * 2 + 1), (1 * 2, 2 * 2)  # fine-grid cells on the ice road and the sand road
    assert true_spread[ice] == pytest.approx(0.05) and her_spread[ice] >= 0.6
    assert her_speed[sand] / true_speed[sand] == pytest.approx(10.0, rel=1e-4)
    assert her_speed[ice] == pytest.approx(true_speed[ice])


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["floor"].update(noise=float("nan")), r"floor.noise=nan must be a finite number"),
    (lambda d: d.update(v_max=float("inf")), r"v_max=inf must be a finite number"),
    (lambda d: d.update(horizon=float("inf")), r"horizon=inf must be an integer"),
    (lambda d: d.update(horizon=float("nan")), r"horizon=nan must be an integer"),
    (lambda d: d.update(goal_reward=float("-inf")), r"goal_reward=-inf must be a finite number"),
])
def test_nan_or_infinite_layout_values_are_refused(edit, message: str) -> None:
    """A NaN noise or an infinite speed used to train an agent that never moves."""
    data = copy.deepcopy(d1())
    edit(data)
    with pytest.raises(LayoutError, match=message):
        Layout.from_dict(data)


@pytest.mark.parametrize("belief, message", [
    ({"terrain": {"ice": {"noise": float("nan")}}}, "must be finite numbers > 0"),
    ({"terrain": {"ice": {"noise": "wet"}}}, r"noise='wet' must be a number"),
    ({"pit_fear": {"amplitude": float("nan"), "length": 1.0}}, "pit_fear_amplitude=nan must be a finite"),
    ({"pit_fear": {"amplitude": 0.5, "length": float("inf")}}, "pit_fear_length=inf must be a finite"),
])
def test_nan_or_infinite_beliefs_are_refused(belief, message: str) -> None:
    from eps_torchrl.humans import make_human

    with pytest.raises(ValueError, match=message):
        make_human("d3", belief=belief)
