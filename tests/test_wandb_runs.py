"""A run's offline W&B run read back: its config as flat keys a W&B filter can use, its group,
job type and tags, its EPS metrics, path figures and query-round tables against frames; a resumed
run continues the same W&B run; logging never changes what a run trains."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import REPO, TINY_SAC, load_recipe, tiny_config
from wandb_records import records, run_of

from eps_torchrl.training.config import ConfigError
from eps_torchrl.training.loggers import flat_config, own_wandb_service, run_identity
from eps_torchrl.training.media import DATA_DIR, answer_name, sample_indices
from eps_torchrl.training.run_folder import RunFolderError

# What every EPS evaluation logs beside return and success (training.progress)
EPS_STORY = ("explicability", "pit_clearance", "lam", "answers", "asked", "u_mean", "u_std",
             "preference_accuracy", "preference_accuracy_her_scores")


def frames_of(rows: list[dict[str, str]], key: str, step: str = "eval/step") -> list[int]:
    """The frames (the group's step) of the history rows holding ``key``."""
    return [int(json.loads(row[step])) for row in rows if key in row]


def test_the_identity_of_a_config() -> None:
    config = {"method": "eps", "world": "agent", "oracle": True, "domain": {"name": "d1", "size": 7},
              "human": {"kind": "default", "beta": 1.0}, "logger": {"group": None, "tags": ["mine"]}}
    found = run_identity(config, "d1")
    assert found["group"] == "d1" and found["job_type"] == "eps_oracle"  # the grid's name for the variant
    assert found["tags"] == ["human=default", "oracle", "mine"]
    learned = {**config, "oracle": False, "lam": 0.5, "seed": 2}
    assert run_identity(learned, "d1")["name"] == "eps-d1-lam0.5-seed2"
    unbiased = {**config, "oracle": False, "human": {"kind": "unbiased"}}
    assert run_identity(unbiased, "d3")["job_type"] == "eps_unbiased"
    assert run_identity({"method": "sac", "seed": 1}, "d1")["name"] == "sac-d1-seed1"
    assert found["config"]["domain"] == "d1" and found["config"]["domain_spec.size"] == 7
    assert found["config"]["human.beta"] == 1.0
    assert flat_config({"a": {"b": {"c": 1}, "d": []}}) == {"a.b.c": 1, "a.d": []}
    assert run_identity({**config, "logger": {"group": "grid-d1"}}, "d1")["group"] == "grid-d1"


def test_an_eps_run_reads_back_with_its_identity_and_frames_as_its_steps(tmp_path: Path) -> None:
    eps = load_recipe("eps_sac")
    eps.train_eps(tiny_config("eps_sac", tmp_path, "logger=wandb", "frames=400", "lam=2"))
    run, history = run_of(tmp_path)
    assert run.run_group == "d1" and run.job_type == "eps" and list(run.tags) == ["human=default"]
    config = {item.key: json.loads(item.value_json) for item in run.config.update}
    assert config["method"] == "eps" and config["domain"] == "d1" and config["lam"] == 2.0
    assert config["seed"] == 0 and config["human.kind"] == "default" and config["oracle"] is False
    assert config["preferences.queries"] == 40 and config["domain_spec.size"] == 7
    evals = [row for row in history if "eval/return_mean" in row]  # TorchRL's step metric: env frames
    assert [int(json.loads(row["eval/step"])) for row in evals] == [200, 400]
    resumed = tmp_path / "checkpoints" / "last.pt"
    eps.train_eps(tiny_config("eps_sac", tmp_path, "logger=wandb", "frames=600", "lam=2", f"resume={resumed}"))
    runs = sorted((tmp_path / "wandb").glob("offline-run-*"))
    assert len({p.name.rsplit("-", 1)[1] for p in runs}) == 1  # the same W&B run id, continued


def test_an_eps_run_logs_its_story_figures_and_query_rounds_against_frames(tmp_path: Path) -> None:
    eps = load_recipe("eps_sac")
    eps.train_eps(tiny_config("eps_sac", tmp_path, "logger=wandb", "frames=600", "lam=2"))
    _, history = run_of(tmp_path)
    assert frames_of(history, "eval/return_mean") == [200, 400, 600]
    for key in EPS_STORY:
        assert frames_of(history, f"eval/{key}") == [200, 400, 600], key
    assert frames_of(history, "eval/paths/_type") == [200, 400, 600]  # one path figure per evaluation
    assert frames_of(history, "final/paths/_type", "final/step") == [600]
    assert frames_of(history, "final/learning_curves/_type", "final/step") == [600]
    assert frames_of(history, "prefs/round/_type", "prefs/step") == [200, 400]  # one table per round
    run = next((tmp_path / "wandb").glob("offline-run-*"))
    metrics = {r.metric.name: r.metric.step_metric for r in records(next(run.glob("run-*.wandb")))
               if r.WhichOneof("record_type") == "metric"}
    for key in ("eval/explicability", "eval/preference_accuracy", "eval/paths", "prefs/round",
                "train/loss_actor"):
        assert metrics[key] == key.split("/")[0] + "/step", key  # define_metric: charted against frames
    assert len(list((run / "files" / "media" / "images" / "eval").glob("paths_*.png"))) == 3
    tables = sorted((run / "files" / "media" / "table" / "prefs").glob("round_*.table.json"))
    first = json.loads(tables[0].read_text())
    assert first["columns"] == ["frames", "pair", "picture", "first", "second", "answer", "annotator",
                                "model_before", "model_after"]
    assert len(first["data"]) == 8
    assert {row[5] for row in first["data"]} <= {"first", "second", "equal", "skipped"}
    assert all(row[7] is None and 0 <= row[8] <= 1 for row in first["data"])  # no fit before the first round
    later = json.loads(tables[1].read_text())["data"]
    assert all(0 <= row[7] <= 1 for row in later) and min(row[1] for row in later) >= 20  # pairs 20..39
    # the tables' pictures are staged inside the run's folder, not the user's home
    staged = list((tmp_path / "wandb" / "artifacts" / "staging").iterdir())
    assert sum(p.read_bytes()[:4] == b"\x89PNG" for p in staged) == 16 and DATA_DIR not in os.environ
    curve = json.loads((tmp_path / "learning_curve.json").read_text())
    assert all(key in curve[-1] for key in EPS_STORY) and (tmp_path / "learning_curves.png").is_file()


def test_logging_and_measuring_never_change_what_a_run_trains(tmp_path: Path) -> None:
    """The same run with W&B (figures, tables, predictions) and without: the same numbers."""
    eps = load_recipe("eps_sac")
    found = {backend: eps.train_eps(tiny_config("eps_sac", tmp_path / backend, f"logger={backend}", "lam=2"))
             for backend in ("wandb", "none")}
    timing = ("wall_seconds", "peak_rss_mb")
    assert ({k: v for k, v in found["wandb"].items() if k not in timing}
            == {k: v for k, v in found["none"].items() if k not in timing})
    curves = [[{k: v for k, v in row.items() if k != "wall_seconds"}
               for row in json.loads((tmp_path / b / "learning_curve.json").read_text())] for b in found]
    assert curves[0] == curves[1] and "explicability" in curves[1][0]


def test_a_bad_logger_setting_is_refused_in_one_line_before_anything_is_written(tmp_path: Path) -> None:
    eps = load_recipe("eps_sac")
    with pytest.raises(ConfigError, match=r"logger.mode='onlin' is not allowed; allowed: \['offline'"):
        eps.train_eps(tiny_config("eps_sac", tmp_path / "run", "logger=wandb", "logger.mode=onlin"))
    assert not (tmp_path / "run").exists()
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "wandb").write_text("not a folder")  # W&B cannot write into it
    with pytest.raises(RunFolderError, match="logger=wandb writes to .*wandb, which cannot be written"):
        eps.train_eps(tiny_config("eps_sac", tmp_path / "run", "logger=wandb"))
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["wandb"]
    # a finished run is refused before overwrite=true removes anything
    eps.train_eps(tiny_config("eps_sac", tmp_path / "done", "logger=none", "frames=200"))
    before = sorted(p.name for p in (tmp_path / "done").iterdir())
    (tmp_path / "done" / "wandb").write_text("not a folder")
    with pytest.raises(RunFolderError, match="not a folder"):
        eps.train_eps(tiny_config("eps_sac", tmp_path / "done", "logger=wandb", "overwrite=true"))
    assert sorted(p.name for p in (tmp_path / "done").iterdir()) == sorted([*before, "wandb"])


def test_the_query_table_samples_evenly_and_names_answers() -> None:
    assert sample_indices(5, 8) == [0, 1, 2, 3, 4]
    assert sample_indices(150, 8) == [0, 21, 43, 64, 85, 106, 128, 149]
    assert sample_indices(150, 1) == [0]
    assert [answer_name(v, False) for v in (1.0, 0.0, 0.5, 0.7)] == ["first", "second", "equal", "0.70"]
    assert answer_name(float("nan"), True) == "skipped"


def test_a_hydra_sweep_gives_each_job_its_run_dir_and_one_w_and_b_group(tmp_path: Path) -> None:
    """``-m seed=0,1``: two runs, each in its own folder and W&B run, in one group; hydra writes
    only the sweep's multirun.yaml; rerun, each finished job is refused in a line and the sweep exits 2."""
    command = [sys.executable, str(REPO / "recipes" / "sac.py"), "-m", "seed=0,1", *TINY_SAC, "logger=wandb"]
    env = {**own_wandb_service(os.environ), "PYTHONPATH": str(REPO)}  # its own W&B service, not pytest's
    subprocess.run(command, cwd=tmp_path, env=env, check=True, capture_output=True, text=True)
    (sweep,) = (tmp_path / "runs" / "sweeps").iterdir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    assert [p.name for p in sweep.iterdir()] == ["multirun.yaml"]
    groups = set()
    for seed in (0, 1):
        folder = tmp_path / "runs" / "sac" / "d1" / f"seed{seed}"
        assert json.loads((folder / "eval.json").read_text())["seed"] == seed
        run, _ = run_of(folder)
        groups.add(run.run_group)
    assert groups == {f"d1-sweep-{sweep.name}"}
    again = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    refused = [line for line in again.stderr.splitlines() if line.startswith("error:")]
    assert again.returncode == 2 and len(refused) == 3 and "already holds a run" in refused[0]
    assert "2 job(s) of the sweep were refused" in refused[-1]
