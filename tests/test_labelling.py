"""The labelling service: store, API refusals, surviving a kill, import/export, human=web."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from functools import partial
from pathlib import Path

import pytest
import torch
from helpers import answer_like_a_person, load_recipe, request, rollout_pairs, tiny_config

from eps_torchrl.labelling import LabelError, LabellingServer, LabelStore, WebLabeler, navigation_clips
from eps_torchrl.preferences import PreferenceDataset


def filled_store(path: Path, n: int = 4, **kwargs) -> LabelStore:
    store = LabelStore(path, **kwargs)
    pairs = rollout_pairs(n)
    store.add_pairs(pairs, navigation_clips(pairs, 7))
    return store




# ---------------------------------------------------------------------- the store
def test_store_offers_each_pair_once_and_records_who_and_when(tmp_path: Path) -> None:
    store = filled_store(tmp_path / "labels.sqlite")
    first = store.next_pair("alice")
    assert first["id"] == 1 and first["left"]["kind"] == "path" and len(first["left"]["points"]) == 6
    store.answer(1, "alice", "left")
    assert store.next_pair("bob")["id"] == 2  # answered pairs leave everyone's queue
    store.answer(2, "bob", "cant_tell")
    assert store.progress("alice") == {"pairs": 4, "open": 2, "answers": 2, "mine": 1}
    dataset = store.to_dataset()
    assert dataset.annotators == ["alice", "bob"]
    assert dataset.labels[0] == 1.0 and math.isnan(dataset.labels[1]) and bool(dataset.skipped[1])
    assert torch.equal(dataset.pairs["observation"][0], rollout_pairs()["observation"][0])


def test_store_refuses_bad_answers_and_writes_nothing(tmp_path: Path) -> None:
    store = filled_store(tmp_path / "labels.sqlite", n=2)
    store.answer(1, "alice", "right")
    for args, status, message in [((9, "alice", "left"), 404, "pair 9 does not exist"),
                                  ((1, "alice", "left"), 409, "already answered"),
                                  ((2, "alice", "up"), 400, "choice='up' is not allowed"),
                                  ((2, "", "left"), 400, "annotator=''"),
                                  (("2", "alice", "left"), 400, "pair_id='2'")]:
        with pytest.raises(LabelError, match=message) as err:
            store.answer(*args)
        assert err.value.status == status
    assert len(store.answers()) == 1


def test_several_people_per_pair_when_asked(tmp_path: Path) -> None:
    store = filled_store(tmp_path / "labels.sqlite", n=1, answers_per_pair=2)
    store.answer(1, "alice", "left")
    assert store.next_pair("alice") is None and store.next_pair("bob")["id"] == 1
    store.answer(1, "bob", "equal")
    assert store.next_pair("carol") is None


def test_a_pair_handed_to_one_person_goes_to_no_one_else_while_her_lease_lasts(tmp_path: Path) -> None:
    """answers_per_pair=1 used to hand the same pair to everyone (up to 8 answers a pair)."""
    store = filled_store(tmp_path / "labels.sqlite", n=3, lease_s=0.5)
    assert [store.next_pair(who)["id"] for who in ("ann", "bob", "cat")] == [1, 2, 3]
    assert store.next_pair("dan") is None  # every pair is out with someone
    assert store.next_pair("ann")["id"] == 1  # a reload shows her the same pair
    time.sleep(0.6)  # bob walked away: his lease ran out
    assert store.next_pair("dan")["id"] == 1
    store.answer(1, "dan", "left")
    with pytest.raises(LabelError, match=r"pair 1 already has its 1 answer\(s\)") as late:
        store.answer(1, "ann", "right")  # ann's lease had expired and dan answered first
    assert late.value.status == 409 and len(store.answers()) == 1


def test_no_pair_gets_more_answers_than_asked_even_without_a_lease(tmp_path: Path) -> None:
    store = filled_store(tmp_path / "labels.sqlite", n=1, answers_per_pair=2)
    store.answer(1, "ann", "left")
    store.answer(1, "bob", "right")
    with pytest.raises(LabelError, match="already has its 2 answer"):
        store.answer(1, "cat", "left")
    assert [a.annotator for a in store.answers()] == ["ann", "bob"]


def test_dataset_import_then_export_is_identical(tmp_path: Path) -> None:
    dataset = PreferenceDataset()
    dataset.append(rollout_pairs(), torch.tensor([1.0, 0.0, 0.5, float("nan")]), "alice", when=100.0)
    dataset.append(rollout_pairs(seed=1), torch.ones(4), "bob", when=torch.arange(4.0) + 200)
    store = LabelStore(tmp_path / "labels.sqlite")
    store.import_dataset(dataset, navigation_clips(dataset.pairs, 7))
    assert store.to_dataset().equals(dataset)
    assert store.progress()["open"] == 0


def test_cli_import_export_round_trip_and_errors(tmp_path: Path) -> None:
    dataset = PreferenceDataset()
    dataset.append(rollout_pairs(), torch.tensor([1.0, 0.0, 0.5, 1.0]), "alice", when=5.0)
    dataset.save(tmp_path / "in.npz")
    cli = [sys.executable, "-m", "eps_torchrl.labelling"]
    db = tmp_path / "labels.sqlite"
    done = subprocess.run([*cli, "import", "--db", db, "--dataset", tmp_path / "in.npz", "--domain", "d1"],
                          capture_output=True, text=True, check=True)
    assert "imported 4 pairs" in done.stdout
    subprocess.run([*cli, "export", "--db", db, "--out", tmp_path / "out.npz"], check=True,
                   capture_output=True)
    assert PreferenceDataset.load(tmp_path / "out.npz").equals(dataset)
    subprocess.run([*cli, "import", "--db", db, "--dataset", tmp_path / "in.npz", "--domain", "d1",
                    "--pairs-only"], check=True, capture_output=True)
    assert LabelStore(db).progress() == {"pairs": 8, "open": 4, "answers": 4, "mine": 0}
    missing = subprocess.run([*cli, "export", "--db", tmp_path / "none.sqlite", "--out", tmp_path / "x.npz"],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    assert not (tmp_path / "none.sqlite").exists() and not (tmp_path / "x.npz").exists()


def dataset_file(path: Path, annotator: str = "alice", **edits) -> Path:
    """A saved dataset, then its arrays or metadata edited (``meta=`` a dict merged into it)."""
    import numpy as np

    dataset = PreferenceDataset()
    dataset.append(rollout_pairs(), torch.tensor([1.0, 0.0, 0.5, 1.0]), annotator, when=5.0)
    dataset.save(path)
    if edits:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        meta = {**json.loads(arrays["meta"].tobytes().decode()), **edits.pop("meta", {})}
        arrays.update(edits, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
        np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("edit, message", [
    ({"annotator": "x" * 100}, "annotator="),
    ({"annotator": "bad\nname"}, "annotator="),
    ({"meta": {"segment_length": "six"}}, "segment_length='six' is not a positive integer"),
    ({"meta": {"annotators": "alice"}}, "annotators='alice' is not a list of names"),
    ({"labels": [[1.0, 0.0, 0.5, 1.0]]}, "labels has shape [1, 4]"),
    ({"labels": [1.0, 0.0, 0.3, 1.0]}, "a label that is not 1, 0 or 0.5"),
    ({"annotator_ids": [0, 0, 0, 7]}, "annotator_ids run from 0 to 7 but there are 1 annotators"),
])
def test_a_refused_import_adds_nothing_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                   edit: dict, message: str) -> None:
    """Pairs used to be committed before answers were checked (stray open pairs, duplicated on a
    retry), bad metadata or arrays gave 13-23-line tracebacks, and an empty database was left."""
    import numpy as np

    from eps_torchrl.labelling.__main__ import main

    edit = {k: np.asarray(v) if isinstance(v, list) else v for k, v in edit.items()}
    annotator = edit.pop("annotator", "alice")
    bad = dataset_file(tmp_path / "bad.npz", annotator, **edit)
    new_db, db = tmp_path / "new.sqlite", tmp_path / "labels.sqlite"
    assert main(["import", "--db", str(db), "--dataset", str(dataset_file(tmp_path / "ok.npz")),
                 "--domain", "d1"]) == 0
    capsys.readouterr()
    for target in (db, new_db):
        assert main(["import", "--db", str(target), "--dataset", str(bad), "--domain", "d1"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1, err
    assert LabelStore(db).progress() == {"pairs": 4, "open": 0, "answers": 4, "mine": 0}
    assert not new_db.exists() and not Path(f"{new_db}-wal").exists()


# ---------------------------------------------------------------------- the API
@pytest.fixture
def service(tmp_path: Path):
    store = filled_store(tmp_path / "labels.sqlite", n=3)
    server = LabellingServer(store, background=b"png", port=0, token="secret").start()
    yield server
    server.stop()


def api(server: LabellingServer, route: str) -> str:
    host, port = server.httpd.server_address[:2]
    return f"http://{host}:{port}{route}"


def test_pages_clips_and_answers_through_the_api(service: LabellingServer) -> None:
    assert service.url.startswith("http://127.0.0.1:") and "token=secret" in service.url
    with urllib.request.urlopen(service.url, timeout=10) as page:
        text = page.read().decode()
    assert "behaving the way\nyou expected" in text  # the expectation question
    status, body = request(api(service, "/api/next?token=secret&who=ann"))
    assert status == 200 and body["pair"]["id"] == 1 and body["progress"]["open"] == 3
    status, body = request(api(service, "/api/answer?token=secret"),
                           {"pair_id": 1, "who": "ann", "choice": "equal"})
    assert status == 200 and body["progress"] == {"pairs": 3, "open": 2, "answers": 1, "mine": 1}
    status, _ = request(api(service, "/api/answer"), {"pair_id": 2, "who": "ann", "choice": "left"},
                        headers={"X-Label-Token": "secret"})
    assert status == 200
    assert [a.choice for a in service.store.answers()] == ["equal", "left"]


@pytest.mark.parametrize("route, body, status, message", [
    ("/api/answer?token=wrong", {"pair_id": 1, "who": "ann", "choice": "left"}, 403, "token"),
    ("/api/answer", {"pair_id": 1, "who": "ann", "choice": "left"}, 403, "token"),
    ("/api/answer?token=secret", {"pair_id": 99, "who": "ann", "choice": "left"}, 404, "pair 99"),
    ("/api/answer?token=secret", {"pair_id": 1, "who": "ann", "choice": "up"}, 400, "choice='up'"),
    ("/api/answer?token=secret", {"pair_id": 1, "who": "ann"}, 400, "send exactly"),
    ("/api/answer?token=secret", {"pair_id": 1, "who": "ann", "choice": "left", "x": 1}, 400, "exactly"),
    ("/api/answer?token=secret", b"{not json", 400, "not JSON"),
    ("/api/answer?token=secret", b"x" * 5000, 413, "5000 bytes"),
    ("/api/unknown?token=secret", {}, 404, "no endpoint"),
    # these three dropped the connection with a traceback in the server's log
    ("/api/answer?token=secret", {"pair_id": 1, "who": "ann", "choice": ["left"]}, 400, "choice=\"['left']\""),
    ("/api/answer?token=secret", {"pair_id": 1, "who": "ann", "choice": {}}, 400, "choice='{}'"),
    ("/api/answer?token=secret", {"pair_id": 2**70, "who": "ann", "choice": "left"}, 400, "positive integer"),
    ("/api/answer?token=secret", {"pair_id": -1, "who": "ann", "choice": "left"}, 400, "positive integer"),
    ("/api/answer?token=secret", {"pair_id": 1, "who": ["ann"], "choice": "left"}, 400, "annotator=['ann']"),
])
def test_bad_requests_get_a_4xx_and_write_nothing(service, route, body, status, message) -> None:
    got, reply = request(api(service, route), body)
    assert got == status and message in reply["error"]
    assert service.store.answers() == []


def test_a_second_answer_by_the_same_person_is_refused(service: LabellingServer) -> None:
    answer = {"pair_id": 1, "who": "ann", "choice": "left"}
    assert request(api(service, "/api/answer?token=secret"), answer)[0] == 200
    status, reply = request(api(service, "/api/answer?token=secret"), {**answer, "choice": "right"})
    assert status == 409 and "already answered" in reply["error"]
    assert [a.choice for a in service.store.answers()] == ["left"]


def test_every_page_needs_the_token(service: LabellingServer) -> None:
    for route in ("/instructions", "/label", "/label.js", "/domain.png", "/api/next?who=a"):
        assert request(api(service, route))[0] == 403


# ---------------------------------------------------------------------- surviving a kill
def test_killed_service_keeps_every_acknowledged_answer(tmp_path: Path) -> None:
    db = tmp_path / "labels.sqlite"
    filled_store(db, n=400)

    def start() -> tuple[subprocess.Popen, str]:
        proc = subprocess.Popen([sys.executable, "-m", "eps_torchrl.labelling", "serve", "--db", str(db),
                                 "--port", "0", "--token", "t"], stdout=subprocess.PIPE, text=True)
        url = proc.stdout.readline().split("open ")[1].strip()
        return proc, url.split("/instructions")[0]

    proc, base = start()
    acknowledged: list[int] = []

    def label() -> None:  # three people answering as fast as they can
        def person(who: str, ids: range) -> None:
            for pair_id in ids:
                try:
                    status, _ = request(f"{base}/api/answer?token=t",
                                        {"pair_id": pair_id, "who": who, "choice": "left"})
                except OSError:
                    return  # the service died mid-request: this answer was never acknowledged
                if status == 200:
                    acknowledged.append(pair_id)
        people = [threading.Thread(target=person, args=(f"p{i}", range(1 + i, 401, 3))) for i in range(3)]
        for t in people:
            t.start()
        for t in people:
            t.join()

    labelling = threading.Thread(target=label)
    labelling.start()
    while len(acknowledged) < 30:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    labelling.join()
    proc.wait()
    assert 30 <= len(acknowledged) < 400
    proc, base = start()  # restart on the same database
    try:
        status, progress = request(f"{base}/api/progress?token=t")
        stored = {a.pair_id for a in LabelStore(db).answers()}
        assert set(acknowledged) <= stored and status == 200 and progress["answers"] == len(stored)
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.slow  # about 1,200 answers through HTTP with a kill -9 in the middle
def test_eight_labellers_under_load_lose_no_acknowledged_answer_and_no_pair_is_answered_twice(
        tmp_path: Path) -> None:
    db = tmp_path / "labels.sqlite"
    filled_store(db, n=1200)

    def start() -> tuple[subprocess.Popen, str]:
        proc = subprocess.Popen([sys.executable, "-m", "eps_torchrl.labelling", "serve", "--db", str(db),
                                 "--port", "0", "--token", "t"], stdout=subprocess.PIPE, text=True)
        return proc, proc.stdout.readline().split("open ")[1].strip().split("/instructions")[0]

    acknowledged: list[tuple[int, str]] = []
    conflicts: list[int] = []

    def person(base: str, who: str) -> None:  # asks for a pair, answers it, again, as fast as she can
        while True:
            try:
                status, body = request(f"{base}/api/next?token=t&who={who}")
                if status != 200 or body["pair"] is None:
                    return
                pair_id = body["pair"]["id"]
                status, _ = request(f"{base}/api/answer?token=t", {"pair_id": pair_id, "who": who,
                                                                   "choice": "left"})
            except OSError:
                return  # the service died mid-request: this answer was never acknowledged
            if status == 200:
                acknowledged.append((pair_id, who))
            elif status == 409:
                conflicts.append(pair_id)

    def wave(base: str) -> list[threading.Thread]:
        people = [threading.Thread(target=person, args=(base, f"p{i}")) for i in range(8)]
        for t in people:
            t.start()
        return people

    proc, base = start()
    people = wave(base)
    while len(acknowledged) < 500:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    for t in people:
        t.join()
    proc.wait()
    before_kill = len(acknowledged)
    proc, base = start()  # the same database; the same eight people carry on
    try:
        for t in wave(base):
            t.join()
    finally:
        proc.kill()
        proc.wait()
    stored = LabelStore(db).answers()
    assert len(acknowledged) >= 1000 and before_kill >= 500
    assert set(acknowledged) <= {(a.pair_id, a.annotator) for a in stored}  # nothing acknowledged lost
    per_pair: dict[int, int] = {}
    for a in stored:
        per_pair[a.pair_id] = per_pair.get(a.pair_id, 0) + 1
    assert max(per_pair.values()) == 1 and len(stored) <= 1200  # answers_per_pair=1 held under load
    print(f"\nlabelling load: 8 people, {len(acknowledged)} acknowledged answers ({before_kill} before the "
          f"kill -9), {len(stored)} stored, {len(conflicts)} refused as taken, at most "
          f"{max(per_pair.values())} answer a pair")


# ---------------------------------------------------------------------- in the loop
@pytest.mark.parametrize("kind", ["web", pytest.param("web_async", marks=pytest.mark.slow)])  # async: slow
def test_human_web_trains_on_answers_given_through_the_service(tmp_path: Path, kind: str) -> None:
    eps, config = load_recipe("eps_sac"), partial(tiny_config, "eps_sac")

    stop = threading.Event()
    person = threading.Thread(target=answer_like_a_person,
                              args=(tmp_path / "labelling.json", "ann", stop), daemon=True)
    person.start()
    try:
        result = eps.train_eps(config(tmp_path, f"human={kind}", "human.web.port=0",
                                      "human.web.timeout_s=60"))
    finally:
        stop.set()
        person.join(timeout=10)
    data = PreferenceDataset.load(tmp_path / "preferences.npz")
    assert result["human"] == kind and result["measured_with"] == "d1-default"
    assert data.annotators == ["ann"] and result["preference_accuracy"] is None
    store = LabelStore(tmp_path / "labels.sqlite")
    assert store.progress()["pairs"] == 40  # the query budget, all sent to the service
    if kind == "web":  # waited for every round: every pair answered and trained on
        assert len(data) == 40
    else:  # trained on: answers that came in time are in, none twice
        assert 0 < len(data) <= 40
    assert len({float(t) for t in data.times}) == len(data)  # each answer kept its own time


def test_web_labeler_times_out_and_collects_late_answers_next_round(tmp_path: Path) -> None:
    store = LabelStore(tmp_path / "labels.sqlite")
    lines: list[str] = []
    labeler = WebLabeler(store, lambda p: navigation_clips(p, 7), wait=True, timeout_s=0.2,
                         poll_s=0.05, announce=lines.append)
    first = labeler.answer(rollout_pairs(2))
    assert len(first) == 0 and "timeout: 0 of 2" in lines[-1]
    store.answer(1, "ann", "left")  # a late answer to round one
    threading.Timer(0.1, lambda: [store.answer(i, "ann", "right") for i in (2, 3, 4)]).start()
    second = labeler.answer(rollout_pairs(2, seed=1))
    assert len(second) == 4 and second.labels.tolist() == [1.0, 0.0, 0.0, 0.0]
    assert labeler.state_dict() == {"cursor": 4}


def test_bad_web_settings_are_refused(tmp_path: Path) -> None:
    config = partial(tiny_config, "eps_sac")

    from eps_torchrl.training.config import ConfigError, validate

    for override, message in [("human.web.port=70000", "human.web.port=70000"),
                              ("human.web.timeout_s=-1", "human.web.timeout_s=-1"),
                              ("human.kind=robot", "human.kind='robot'")]:
        with pytest.raises(ConfigError, match=message):
            validate(config(tmp_path, "human=web", override))



def test_a_web_run_resumes_on_a_new_token_and_keeps_its_answers(tmp_path: Path) -> None:
    eps, config = load_recipe("eps_sac"), partial(tiny_config, "eps_sac")

    from eps_torchrl.training.checkpoint import CheckpointError

    stop = threading.Event()
    person = threading.Thread(target=answer_like_a_person,
                              args=(tmp_path / "labelling.json", "ann", stop), daemon=True)
    person.start()
    try:
        eps.train_eps(config(tmp_path, "human=web", "human.web.port=0", "human.web.token=first",
                             "human.web.timeout_s=60", "frames=300"))
        last = tmp_path / "checkpoints" / "last.pt"
        with pytest.raises(CheckpointError, match="human.kind='web' but this run has human.kind='default'"):
            eps.train_eps(config(tmp_path, f"resume={last}"))
        result = eps.train_eps(config(tmp_path, "human=web", "human.web.port=0", "human.web.timeout_s=60",
                                      "human.web.token=second", f"resume={last}"))
    finally:
        stop.set()
        person.join(timeout=10)
    assert result["frames"] == 600 and result["queries"] == 40
    assert json.loads((tmp_path / "labelling.json").read_text())["token"] == "second"
    assert len(LabelStore(tmp_path / "labels.sqlite").answers()) == 40
