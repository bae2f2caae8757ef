"""The documentation: the site builds with no broken link or reference, the configuration page is
the schema's, and no file points at a machine's folders or at files outside the repository."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from helpers import REPO

from eps_torchrl.training import config_docs


def test_the_site_builds_strictly(tmp_path: Path) -> None:
    """``mkdocs build --strict``: a broken link, a missing page or an API reference that does not
    resolve fails the build."""
    site = str(tmp_path / "site")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", site],
                          cwd=REPO, capture_output=True, text=True, timeout=240,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "PreferenceLearner" in api and "ReshapedReward" in api and "make_sac_updater" in api


def test_the_configuration_page_is_the_schema() -> None:
    page = (REPO / "docs" / "configuration.md").read_text()
    hint = "regenerate: python -m eps_torchrl.training.config_docs > docs/configuration.md"
    assert page == config_docs.markdown(), hint
    listed = set(re.findall(r"^\| `([\w.]+)` \|", page, re.M))
    assert listed == config_docs.all_keys() and {"lam", "preferences.bound", "human.web.port"} <= listed


def committed_text_files() -> dict[str, str]:
    listing = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True)
    names = listing.stdout.split()
    out = {}
    for name in names:
        data = (REPO / name).read_bytes() if (REPO / name).is_file() else b""
        if b"\0" not in data[:8192]:
            out[name] = data.decode("utf-8", errors="replace")
    return out


def test_no_committed_file_holds_a_machine_path_or_points_outside_the_repository() -> None:
    machine = re.compile(r"(^|[^A-Za-z0-9_./])/(tmp|work|root|home|Users)/")
    outside = re.compile(r"\.\./shared|FORMULATION\.md|DESIGN\.md")
    found = [f"{name}:{i + 1}" for name, text in committed_text_files().items() if name != "tests/test_docs.py"
             for i, line in enumerate(text.splitlines()) if machine.search(line) or outside.search(line)]
    assert not found, found
