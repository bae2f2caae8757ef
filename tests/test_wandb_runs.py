"""A run's offline W&B run read back: its config as flat keys a W&B filter can use, its group,
job type and tags, and its metrics against frames; a resumed run continues the same W&B run."""

from __future__ import annotations

import json
from pathlib import Path

from helpers import load_recipe, tiny_config
from wandb_records import run_of

from eps_torchrl.training.loggers import flat_config, run_identity


def test_the_identity_of_a_config() -> None:
    config = {"method": "eps", "world": "agent", "oracle": True, "domain": {"name": "d1", "size": 7},
              "human": {"kind": "default", "beta": 1.0}, "logger": {"group": None, "tags": ["mine"]}}
    found = run_identity(config, "d1")
    assert found["group"] == "d1" and found["job_type"] == "eps"
    assert found["tags"] == ["human=default", "oracle", "mine"]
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
