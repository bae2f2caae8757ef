"""The documentation: the site builds with no broken link or reference, the configuration page is
the schema's, every Python snippet runs or is a verbatim excerpt of a file that does, and no file
points at a machine's folders or at files outside the repository."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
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


PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
EXCERPT = re.compile(r"<!-- excerpt: ([\w./-]+) -->\n```python\n(.*?)```", re.S)
SNIPPET = re.compile(r"(<!-- excerpt: [\w./-]+ -->\n)?```python\n(.*?)```", re.S)


def is_excerpt(block: str, source: str) -> bool:
    """``block`` is a run of consecutive lines of ``source``, dedented alike."""
    want, lines = block.splitlines(), source.splitlines()
    return any(textwrap.dedent("\n".join(lines[i:i + len(want)])).splitlines() == want
               for i in range(len(lines) - len(want) + 1))


def test_every_excerpt_is_verbatim_from_its_file() -> None:
    """A snippet marked ``<!-- excerpt: FILE -->`` is FILE's lines as they are (FILE's own tests run it)."""
    found = {(page.name, name): block for page in PAGES for name, block in EXCERPT.findall(page.read_text())}
    assert {("README.md", "examples/compose_eps.py"), ("architecture.md", "recipes/eps_sac.py")} <= set(found)
    assert len(found["README.md", "examples/compose_eps.py"].splitlines()) >= 20
    for (page, name), block in found.items():
        assert is_excerpt(block, (REPO / name).read_text()), f"{page}'s excerpt is not in {name}:\n{block}"


def test_every_other_python_snippet_runs(tmp_path: Path) -> None:
    """Each page's unmarked snippets run in order, each in a fresh namespace, in a fresh process
    in an empty folder (what a user pasting them gets)."""
    runner = ("import sys\nfor i, code in enumerate(sys.argv[1:]):\n"
              "    print(f'--- snippet {i}', flush=True)\n"
              "    exec(compile(code, f'snippet {i}', 'exec'), {})\n")
    ran = 0
    for page in PAGES:
        blocks = [code for marker, code in SNIPPET.findall(page.read_text()) if not marker]
        if not blocks:
            continue
        folder = tmp_path / page.stem
        folder.mkdir()
        done = subprocess.run([sys.executable, "-c", runner, *blocks], cwd=folder, capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, f"{page.name}: {done.stdout[-1500:]}\n{done.stderr[-3000:]}"
        ran += len(blocks)
    assert ran >= 3  # the domains' picture and the two on humans and raters
    assert (tmp_path / "domains" / "domains.png").stat().st_size > 10_000
