"""The appendix's reproduction: methods x domains x lambda x seeds, on Ray, resumable.

``eps-reproduce`` (or ``python -m eps_torchrl.reproduction``) from an installed package; the
repository's ``benchmarks/reproduce.py`` calls the same ``main`` with its results folder.

Every run is a recipe call in ``<out>/runs/<name>``; finished runs are skipped and stopped
ones resume from their checkpoint, so stopping this script (or the machine) at any moment
loses at most the runs in flight since their last checkpoint. Writes ``<out>/table.md``,
``<out>/results.json`` and the figures; ``<out>/grid_clock.json`` keeps each call's time (a
stopped call's too), so ``results.json`` gives the grid's time over all its calls.

    eps-reproduce                                   # the whole grid, local Ray
    eps-reproduce --address auto                    # on a running Ray cluster
    eps-reproduce --domains d1 --seeds 0 --lams 0 1 --frames 6000 --local
    eps-reproduce --stack --bf16    # each lambda sweep of EPS as one stacked group
    eps-reproduce --stack --stack-seeds --bf16   # and each domain's seeds of the rest
    eps-reproduce --stack --stack-seeds --stack-sweep-seeds --bf16   # a domain's sweeps
                                     # of every seed as one group too (15 runs a group, not 5)
                                     # (--bf16: bf16 where the CPU has bf16 instructions, else fp32)
    eps-reproduce --stack --stack-seeds --stack-sweep-seeds --stack-domains --bf16
                                     # and the seed groups of every domain as one (12 runs, not 3)
    eps-reproduce --stack --stack-seeds --bf16 --report progress/   # its runs so far
    eps-reproduce --logger wandb     # every run a W&B run, and the grid's summary run (offline)

``--report DIR`` trains nothing: it writes the table, results.json and figures of the runs
that have finished so far into DIR (a running or stopped grid's progress), leaving the
grid's own files alone.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from eps_torchrl.reproduction import (
    LAMS,
    METHODS,
    GridClock,
    Run,
    figures,
    markdown,
    plan,
    run_local,
    run_on_ray,
    summarise,
    with_curve_return,
    with_pit_clearance,
    with_reference_explicability,
)
from eps_torchrl.reproduction.time_split import time_markdown, time_split
from eps_torchrl.reproduction.wandb_summary import log_grid_summary
from eps_torchrl.utils.atomic import atomic_write
from eps_torchrl.utils.cpu import BF16_MODES, cpu_record

DEFAULT_OUT = Path("runs") / "reproduce"


def main(argv: list[str] | None = None, default_out: Path = DEFAULT_OUT) -> None:
    """Plans the grid from the command line, trains what is not finished, writes the report."""
    ap = argparse.ArgumentParser(prog="eps-reproduce", description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--domains", nargs="+", default=["d1", "d2", "d3", "d4"])
    ap.add_argument("--lams", nargs="+", type=float, default=list(LAMS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--frames", type=int, help="override every run's budget (default: the recipes')")
    ap.add_argument("--eps-overrides", nargs="+", default=[], metavar="KEY=VALUE",
                    help="overrides for the EPS runs only, e.g. preferences.bound=none (the default before)")
    ap.add_argument("--out", type=Path, default=default_out, help=f"the grid's folder (default: {default_out})")
    ap.add_argument("--address", help="a Ray cluster address (default: start Ray on this machine)")
    ap.add_argument("--num-cpus", type=int, help="CPUs for local Ray (default: all)")
    ap.add_argument("--local", action="store_true", help="no Ray: run one after another here")
    ap.add_argument("--stack", action="store_true",
                    help="train each (method, domain, seed) lambda sweep of EPS and oracle EPS as one "
                         "stacked group (recipes/stacked.py): one process, one batched SAC update")
    ap.add_argument("--stack-seeds", action="store_true",
                    help="train each domain's seeds of SAC, the expected policy, DRLHP and unbiased EPS "
                         "as one stacked group")
    ap.add_argument("--stack-sweep-seeds", action="store_true",
                    help="with --stack: each domain's lambda sweeps of EPS and oracle EPS over every seed as "
                         "one stacked group (15 runs at 5 lambdas and 3 seeds, not 5)")
    ap.add_argument("--stack-domains", action="store_true",
                    help="with --stack-seeds: those seed groups over every domain as one group (12 runs "
                         "at 4 domains and 3 seeds, not 3; a domain's EPS sweeps then wait for every "
                         "domain's SAC and expected runs)")
    ap.add_argument("--bf16", nargs="?", const="auto", default="off", choices=BF16_MODES,
                    help="the stacked groups' update and the u^_H fits (preferences.bf16) in bf16 "
                         "autocast: auto (the bare flag) where the CPU has bf16 instructions (fp32 "
                         "elsewhere, where bf16 is slower), on, off")
    ap.add_argument("--device", default="cpu",
                    help="every run's torch device (default cpu); cuda puts each run, or each stacked "
                         "group, on the GPU")
    ap.add_argument("--logger", choices=("csv", "wandb", "none"), default="csv",
                    help="each run's logger (default csv); wandb: every run is a W&B run in the group "
                         "<grid folder>-<domain>, and the report logs the grid's summary run")
    ap.add_argument("--wandb-mode", choices=("offline", "online"), default="offline",
                    help="with --logger wandb: offline (default; wandb sync later) or online")
    ap.add_argument("--report", type=Path, metavar="DIR",
                    help="train nothing: write the table, results.json and figures of the runs of this "
                         "grid that have finished so far into DIR (the grid's own files are left alone)")
    args = ap.parse_args(argv)
    args.out = args.out.resolve()  # the runs' folders are passed to recipe processes
    if args.stack_sweep_seeds and not args.stack:
        ap.error("--stack-sweep-seeds stacks the lambda sweeps of every seed; it needs --stack")
    if args.stack_domains and not args.stack_seeds:
        ap.error("--stack-domains stacks the seed groups of every domain; it needs --stack-seeds")
    root = args.out / "runs"
    extra = [f"frames={args.frames}"] if args.frames else []
    if args.device != "cpu":
        extra.append(f"device={args.device}")
    if args.logger == "wandb" and args.wandb_mode != "offline":
        extra.append(f"logger.mode={args.wandb_mode}")
    # --bf16 reaches the u^_H fits too (preferences.bf16), in every run that fits one
    fit_extra = [f"preferences.bf16={args.bf16}"] if args.bf16 != "off" else []
    runs = plan(args.methods, args.domains, args.lams, args.seeds, root=root, extra=extra,
                eps_extra=args.eps_overrides, fit_extra=fit_extra)
    grid = {"methods": args.methods, "domains": args.domains, "lams": args.lams, "seeds": args.seeds,
            "frames": args.frames, "eps_overrides": args.eps_overrides, "stack": args.stack,
            "stack_seeds": args.stack_seeds, "stack_sweep_seeds": args.stack_sweep_seeds,
            "stack_domains": args.stack_domains, "bf16": args.bf16, "device": args.device,
            "logger": args.logger, "wandb_mode": args.wandb_mode, "runs": len(runs),
            # tasks run at once (on a cluster: not known here, so no clock against the floor)
            "cores": 1 if args.local else None if args.address else (args.num_cpus or os.cpu_count() or 1)}
    if args.report is not None:
        report_progress(runs, root, args.out / "grid_clock.json", args.report, grid)
        return
    root.mkdir(parents=True, exist_ok=True)
    already = sum((root / r.name / "eval.json").is_file() for r in runs)
    print(f"{len(runs)} runs, {already} already finished; logs in {root}", flush=True)
    start = time.perf_counter()
    cpu = cpu_record()  # each call's machine: a grid resumed elsewhere runs at another pace
    clock = GridClock(args.out / "grid_clock.json",
                      note={"finished_before": already, "cpu": cpu, "cores": grid["cores"]}).start()
    bar = tqdm(total=len(runs), initial=0, unit="run")

    def progress(run, result) -> None:
        bar.update(1)
        bar.set_postfix_str(f"{run.name}: return {result['return_mean']:.1f}")

    if args.local:
        results = run_local(runs, root, progress, logger=args.logger, stack=args.stack, bf16=args.bf16,
                            stack_seeds=args.stack_seeds, sweep_seeds=args.stack_sweep_seeds,
                            stack_domains=args.stack_domains)
    else:
        results = run_on_ray(runs, root, address=args.address, num_cpus=args.num_cpus, progress=progress,
                             logger=args.logger, stack=args.stack, bf16=args.bf16, stack_seeds=args.stack_seeds,
                             sweep_seeds=args.stack_sweep_seeds, stack_domains=args.stack_domains)
    bar.close()
    total = clock.stop()
    write_report(runs, results, root, args.out, grid | {
        "finished_before": already, "cpu_this_call": cpu,
        "wall_seconds_this_call": round(time.perf_counter() - start, 1),
        "wall_seconds_all_calls": total, "calls": len(clock.calls), "cores": clock.cores})


def write_report(runs: list[Run], results: dict[str, dict[str, Any]], root: Path, dest: Path,
                 grid: dict[str, Any], heading: str = "") -> None:
    """The table, results.json and figures of ``runs`` (their folders under ``root``) into
    ``dest``; the two files are written atomically, so a stop never leaves half a table."""
    results = with_pit_clearance(runs, with_reference_explicability(runs, results, root), root)
    results = with_curve_return(runs, results, {r.name: root / r.name for r in runs})
    summary = summarise(runs, results)
    summary["grid"] = grid
    # the clock against the floor only once every run is in: a partial clock holds groups in flight
    finished = grid.get("finished", grid.get("runs")) == grid.get("runs")
    summary["time"] = time_split(results, grid.get("wall_seconds_all_calls") or (
        grid.get("wall_seconds_all_calls_so_far") if finished else None), grid.get("cores"),
        methods={r.name: r.method for r in runs})
    text = json.dumps({"summary": summary, "runs": results}, indent=1)
    atomic_write(dest / "results.json", lambda f: f.write(text.encode()))
    table = heading + markdown(summary) + ("\n" + time_markdown(summary["time"]) if summary["time"] else "")
    atomic_write(dest / "table.md", lambda f: f.write(table.encode()))
    written = figures(runs, root, dest)
    print((dest / "table.md").read_text())
    print(f"figures: {', '.join(p.name for p in written)}")
    if grid.get("logger") == "wandb":
        run_id = log_grid_summary(dest, summary, runs, root, written, mode=grid.get("wandb_mode", "offline"))
        print(f"W&B summary run {run_id} in {dest / 'wandb'}")


def report_progress(runs: list[Run], root: Path, clock_file: Path, dest: Path, grid: dict[str, Any]) -> None:
    """``write_report`` of the runs that have an eval.json, with the grid's time so far from its
    clock (read, never written: the grid may be running)."""
    if dest.resolve() == root.parent.resolve():
        raise SystemExit(f"--report {dest} is the grid's own folder; allowed: another folder, so that "
                         "the finished grid's table is not mixed up with a partial one")
    finished = [r for r in runs if (root / r.name / "eval.json").is_file()]
    if not finished:
        raise SystemExit(f"no run of this grid has finished under {root}; nothing to report")
    results = {r.name: json.loads((root / r.name / "eval.json").read_text()) for r in finished}
    grid_clock = GridClock(clock_file) if clock_file.is_file() else None
    so_far, cores = (grid_clock.total_seconds, grid_clock.cores) if grid_clock else (None, None)
    print(f"{len(finished)} of {len(runs)} runs finished", flush=True)
    clock = "" if so_far is None else f", after {so_far:,.0f} s of the grid's clock"
    if len(finished) < len(runs):
        heading = (f"**Partial: {len(finished)} of {len(runs)} runs of the grid had finished{clock}** "
                   f"(`eps-reproduce --report`; the claims and trends below are over those runs only).\n\n")
    else:
        heading = f"**All {len(runs)} runs of the grid had finished{clock}** (`eps-reproduce --report`).\n\n"
    write_report(finished, results, root, dest, grid | {"finished": len(finished), "cores": cores,
                                                      "wall_seconds_all_calls_so_far": so_far}, heading)


if __name__ == "__main__":
    main()
