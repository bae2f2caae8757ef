"""The reproduction grid: which runs, in what order, and running each one resumably.

A run is one recipe call with its own ``run_dir``. Runs that wrote ``eval.json`` are
skipped; a run stopped half-way resumes from its ``checkpoints/last.pt``; so the whole grid
survives being stopped at any moment. Runs that read other runs (policy shaping reads SAC
and DRLHP; EPS compares with SAC and the human-expected policy) wait for them.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from eps_torchrl.training.loggers import own_wandb_service
from eps_torchrl.utils.cpu import check_bf16_mode


def recipe_dir() -> Path:
    """The recipes' folder: ``recipes/`` in the repository, ``eps_torchrl/recipes`` when installed."""
    return Path(str(resources.files("eps_torchrl.recipes")))
METHODS = ("sac", "expected", "drlhp", "eps", "eps_oracle", "eps_unbiased", "policy_shaping")
LAMS = (0.0, 0.5, 1.0, 2.0, 3.0)


@dataclass(frozen=True)
class Run:
    """One recipe call of the grid."""

    method: str
    domain: str
    seed: int
    lam: float | None = None
    needs: tuple[str, ...] = ()  # names of runs that must finish first
    overrides: tuple[str, ...] = field(default=(), compare=False)

    @property
    def name(self) -> str:
        lam = "" if self.lam is None else f"_lam{self.lam:g}"
        return f"{self.method}_{self.domain}{lam}_seed{self.seed}"


def plan(methods: Sequence[str] = METHODS, domains: Sequence[str] = ("d1", "d2", "d3", "d4"),
         lams: Sequence[float] = LAMS, seeds: Sequence[int] = (0, 1, 2), root: Path | None = None,
         extra: Sequence[str] = (), eps_extra: Sequence[str] = (), fit_extra: Sequence[str] = ()) -> list[Run]:
    """The runs of the grid, prerequisites first. ``extra`` overrides go to every run,
    ``eps_extra`` to the EPS runs only (learned, oracle, unbiased), e.g. ``preferences.bound=…``,
    which the other recipes do not know, and ``fit_extra`` to the runs that fit ``u^_H`` (DRLHP,
    learned and unbiased EPS), e.g. ``preferences.bf16=auto``."""
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise ValueError(f"methods {unknown} are not allowed; allowed: {list(METHODS)}")
    root = root or Path("runs")
    runs: list[Run] = []
    for domain in domains:
        for seed in seeds:
            def name(method: str, lam: float | None = None, d: str = domain, s: int = seed) -> str:
                return Run(method, d, s, lam).name

            def folder(method: str) -> str:
                return str(root / name(method))

            # threads=1: the grid runs a task per core at once (a recipe alone takes every core)
            base = [f"domain={domain}", f"seed={seed}", "threads=1", *extra]
            if "sac" in methods or {"eps", "eps_oracle", "policy_shaping", "eps_unbiased"} & set(methods):
                runs.append(Run("sac", domain, seed, overrides=tuple(base)))
            if "expected" in methods:
                runs.append(Run("expected", domain, seed, overrides=(*base, "world=human", "method=expected")))
            if "drlhp" in methods or "policy_shaping" in methods:
                runs.append(Run("drlhp", domain, seed, overrides=(*base, *fit_extra)))
            compare = [f"compare.sac_run={folder('sac')}"]
            needs = [name("sac")]
            if "expected" in methods:
                compare.append(f"compare.expected_run={folder('expected')}")
                needs.append(name("expected"))
            for method, flags in (("eps", list(fit_extra)), ("eps_oracle", ["oracle=true"])):
                if method in methods:
                    for lam in lams:
                        runs.append(Run(method, domain, seed, float(lam), tuple(needs),
                                        (*base, f"lam={lam}", *flags, *compare, *eps_extra)))
            if "eps_unbiased" in methods:
                runs.append(Run("eps_unbiased", domain, seed, 1.0, tuple(needs),
                                (*base, "lam=1.0", "human=unbiased", *compare, *eps_extra, *fit_extra)))
            if "policy_shaping" in methods:
                shaping_needs = [name("sac"), name("drlhp"), *[n for n in needs if n.startswith("expected")]]
                runs.append(Run("policy_shaping", domain, seed, None, tuple(shaping_needs),
                                (*base, f"sac_run={folder('sac')}", f"drlhp_run={folder('drlhp')}",
                                 *[c for c in compare if "expected" in c])))
    return runs


RECIPES = {"sac": "sac", "expected": "sac", "drlhp": "drlhp", "eps": "eps_sac", "eps_oracle": "eps_sac",
           "eps_unbiased": "eps_sac", "policy_shaping": "policy_shaping"}


def grid_name(root: Path) -> str:
    """A grid's name: its folder's (``<out>`` of ``<out>/runs``), which names its W&B groups."""
    return Path(root).parent.name or "grid"


def wandb_group(run: Run, run_dir: Path) -> str:
    """The W&B group of a grid run: the grid's name and the domain (``reproduce-d1``)."""
    return f"{grid_name(run_dir.parent)}-{run.domain}"


def command(run: Run, run_dir: Path, logger: str = "csv") -> list[str]:
    """The recipe call of ``run`` (with ``resume=`` when a checkpoint of it exists)."""
    cmd = [sys.executable, str(recipe_dir() / f"{RECIPES[run.method]}.py"), *run.overrides,
           f"run_dir={run_dir}", f"logger={logger}", f"logger.group={wandb_group(run, run_dir)}"]
    last = run_dir / "checkpoints" / "last.pt"
    if last.is_file() and run.method != "policy_shaping":
        cmd.append(f"resume={last}")
    return cmd


def execute(run: Run, root: Path, logger: str = "csv") -> dict[str, Any]:
    """Runs one grid entry unless its eval.json exists; returns eval.json (raises on failure)."""
    run_dir = root / run.name
    done = run_dir / "eval.json"
    if not done.is_file():
        run_dir.mkdir(parents=True, exist_ok=True)
        _call(command(run, run_dir, logger), root / f"{run.name}.log", run.name)
    return json.loads(done.read_text())


STACKABLE = ("eps", "eps_oracle")  # the lambda sweeps: same recipe, schedule and prerequisites
SEED_STACKABLE = ("sac", "expected", "drlhp", "eps_unbiased")  # one run per seed: stack the seeds


@dataclass(frozen=True)
class Task:
    """Runs executed as one process: a single recipe call, or runs stacked in one group."""

    runs: tuple[Run, ...]

    @property
    def name(self) -> str:
        r = self.runs[0]
        seeds = "+".join(str(s) for s in dict.fromkeys(run.seed for run in self.runs))
        domains = "+".join(dict.fromkeys(run.domain for run in self.runs))
        return r.name if len(self.runs) == 1 else f"{r.method}_{domains}_seed{seeds}_stack{len(self.runs)}"

    @property
    def needs(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(n for r in self.runs for n in r.needs))


def tasks(runs: Sequence[Run], stack: bool = False, stack_seeds: bool = False,
          sweep_seeds: bool = False, stack_domains: bool = False) -> list[Task]:
    """The grid's tasks in plan order (a task sits where its first run is); with ``stack`` each
    (method, domain, seed) sweep over lambda of EPS and oracle EPS is one task, and with
    ``sweep_seeds`` too each (method, domain) sweep over every seed and lambda; with
    ``stack_seeds`` each domain's seeds of SAC, the expected policy, DRLHP and unbiased EPS,
    and with ``stack_domains`` too those seeds of every domain (a small group's step costs more
    per run); a task of several runs trains as one group (``recipes/stacked.py``)."""
    if sweep_seeds and not stack:
        raise ValueError("sweep_seeds=True stacks the lambda sweeps of every seed; it needs stack=True")
    if stack_domains and not stack_seeds:
        raise ValueError("stack_domains=True stacks the seed groups of every domain; it needs stack_seeds=True")
    groups: dict[Any, list[Run]] = {}
    for r in runs:
        key: Any = r.name
        if stack and r.method in STACKABLE:
            # a seed's sweep waits for that seed's SAC and expected runs; across seeds, for all of them
            key = (r.method, r.domain) if sweep_seeds else (r.method, r.domain, r.seed, r.needs)
        elif stack_seeds and r.method in SEED_STACKABLE:
            key = (r.method,) if stack_domains else (r.method, r.domain)
        groups.setdefault(key, []).append(r)
    return [Task(tuple(g)) for g in groups.values()]


def execute_task(task: Task, root: Path, logger: str = "csv", bf16: str = "off") -> dict[str, dict[str, Any]]:
    """Runs a task's unfinished runs (a group when more than one); returns every run's eval.json.

    A stopped group resumes from its group checkpoint. Without one, an unfinished run that has
    its own checkpoint (a lone run stopped half-way, or a group stopped while writing its
    members' outputs) finishes alone from it; the others train as a new group. ``bf16`` is
    ``recipes/stacked.py``'s ``--bf16`` mode (``auto``, ``on`` or ``off``).
    """
    check_bf16_mode(bf16)  # resolved by the group's own process, on the machine it runs on
    pending = [r for r in task.runs if not (root / r.name / "eval.json").is_file()]
    if not pending:
        return _results(task, root)
    group_checkpoint = root / f"{Task(tuple(pending)).name}.pt"
    if not group_checkpoint.is_file():
        for r in [r for r in pending if (root / r.name / "checkpoints" / "last.pt").is_file()]:
            execute(r, root, logger)
            pending.remove(r)
    if len(pending) == 1:
        execute(pending[0], root, logger)
    elif pending:
        cmd = [sys.executable, str(recipe_dir() / "stacked.py"), RECIPES[pending[0].method],
               "--checkpoint", str(group_checkpoint)]
        for r in pending:
            if any(" " in o for o in r.overrides):
                raise ValueError(f"{r.name}: an override holds a space ({list(r.overrides)}); "
                                 "stacked members take space-separated overrides")
            cmd += ["--member", " ".join([*r.overrides, f"run_dir={root / r.name}", f"logger={logger}",
                                          f"logger.group={wandb_group(r, root / r.name)}"])]
        _call([*cmd, "--bf16", bf16] if bf16 != "off" else cmd, root / f"{task.name}.log", task.name)
    return _results(task, root)


def _results(task: Task, root: Path) -> dict[str, dict[str, Any]]:
    return {r.name: json.loads((root / r.name / "eval.json").read_text()) for r in task.runs}


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL it when its parent dies (Linux ``PR_SET_PDEATHSIG``).

    A grid process or Ray worker killed mid-run must not leave its run training on as an
    orphan beside the retry that resumes the same folder. Hand-written: neither subprocess
    nor Ray offers it; elsewhere than Linux it is a no-op."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def _call(cmd: list[str], log_path: Path, name: str) -> None:
    with log_path.open("a") as log:
        log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {shlex.join(cmd)}\n")  # one line per attempt
        log.flush()
        proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT,  # run dirs are absolute
                              env=own_wandb_service(os.environ),
                              preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
    if proc.returncode != 0:
        raise RuntimeError(f"{name} failed (exit {proc.returncode}); see {log_path}")


def run_local(runs: Sequence[Run], root: Path, progress: Callable[[Run, dict], None] | None = None,
              logger: str = "csv", stack: bool = False, bf16: str = "off",
              stack_seeds: bool = False, sweep_seeds: bool = False,
              stack_domains: bool = False) -> dict[str, dict[str, Any]]:
    """Runs the grid one task after another in this process's order (prerequisites come first)."""
    results: dict[str, dict[str, Any]] = {}
    for task in tasks(runs, stack, stack_seeds, sweep_seeds, stack_domains):
        found = execute_task(task, root, logger, bf16)
        results.update(found)
        for run in task.runs:
            if progress is not None:
                progress(run, found[run.name])
    return results


def ready_in_order(runs: Sequence[Run | Task], finished: set[str], started: set[str]) -> list[Run | Task]:
    """The runs (or tasks) not started yet whose prerequisites have all finished, in plan order."""
    return [r for r in runs if r.name not in started and all(n in finished for n in r.needs)]


def run_on_ray(runs: Sequence[Run], root: Path, address: str | None = None, num_cpus: int | None = None,
               progress: Callable[[Run, dict], None] | None = None, logger: str = "csv",
               stack: bool = False, bf16: str = "off", stack_seeds: bool = False,
               sweep_seeds: bool = False, stack_domains: bool = False) -> dict[str, dict[str, Any]]:
    """Runs the grid on Ray, one task (one CPU) per run or stacked group, at most one per CPU in flight.

    A free CPU takes the first task in plan order whose prerequisites have finished. Handing
    Ray every task at once would run all prerequisite-free runs (SAC, DRLHP, ... of every
    domain) before any EPS run, so a grid stopped after hours would hold no EPS result; in
    plan order a domain and seed's runs go before the next one's wherever their prerequisites allow.
    """
    import ray

    ray.init(address=address, num_cpus=None if address else num_cpus, include_dashboard=False,
             log_to_driver=False, ignore_reinit_error=True)
    capacity = max(1, int(ray.cluster_resources().get("CPU", 1)))

    # A task whose worker or node dies is retried on another (Ray's system-failure retries); it
    # resumes its runs from their checkpoints, and its killed run died with its worker.
    @ray.remote(num_cpus=1, max_retries=3, retry_exceptions=False)
    def remote(task: Task) -> dict[str, dict[str, Any]]:
        return execute_task(task, root, logger, bf16)

    todo = tasks(runs, stack, stack_seeds, sweep_seeds, stack_domains)
    results: dict[str, dict[str, Any]] = {}
    started: set[str] = set()
    pending: dict[Any, Task] = {}
    while len(results) < len(runs):
        for task in ready_in_order(todo, set(results), started)[:capacity - len(pending)]:
            pending[remote.remote(task)] = task
            started.add(task.name)
        if not pending:
            missing = sorted({n for t in todo if t.name not in started for n in t.needs} - set(results))
            raise RuntimeError(f"no run can start: prerequisites {missing} are not in the grid")
        ready, _ = ray.wait(list(pending), num_returns=1)
        task = pending.pop(ready[0])
        found = ray.get(ready[0])
        results.update(found)
        for run in task.runs:
            if progress is not None:
                progress(run, found[run.name])
    return results
