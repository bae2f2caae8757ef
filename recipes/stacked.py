"""Several runs of one recipe in one process, their SAC updates stacked (seeds or lambdas at once).

    python recipes/stacked.py eps_sac --member lam=0 --member lam=1 --member lam=3 -- domain=d1 seed=0
    python recipes/stacked.py sac --bf16 --member seed=0 --member seed=1 --member seed=2 -- domain=d3

Each ``--member`` holds that run's overrides (space-separated); the overrides after ``--`` go to
every member. Each member writes the outputs its recipe writes alone, in its own ``run_dir``
(the recipe's default, e.g. ``runs/eps/d1/lam1.0_seed0``, unless given), and its eval.json
records the group under ``stacked_group``. The group checkpoint (``--checkpoint``, by default in
the first member's parent folder) makes a stopped group resume when the same command is rerun.
Members must share the schedule (frames, batches, updates per frame, eval and checkpoint
cadence). ``--bf16`` runs the stacked update's forward in bfloat16 autocast where the CPU has
bf16 instructions (AMX or AVX512-BF16) and in fp32 elsewhere, where bf16 is slower
(``--bf16 on`` forces it, ``--bf16 off`` is the default; ``eps_torchrl.utils.cpu``).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Callable
from pathlib import Path

import drlhp
import eps_sac
import sac
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from eps_torchrl.training.checkpoint import CheckpointError
from eps_torchrl.training.config import ConfigError
from eps_torchrl.training.group import GroupError, RunGroup
from eps_torchrl.training.preference_outputs import summary_line
from eps_torchrl.training.run import BuiltRun, broken_yaml, config_folders
from eps_torchrl.training.stacked_sac import StackedSACError
from eps_torchrl.utils.cpu import BF16_MODES, cpu_record, resolve_bf16

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
BUILDERS: dict[str, Callable[[DictConfig], BuiltRun]] = {
    "eps_sac": eps_sac.build,
    "drlhp": drlhp.build,
    "sac": sac.build,
}


def member_configs(recipe: str, members: list[str], common: list[str]) -> list[DictConfig]:
    """Each member's full config, composed as ``python recipes/<recipe>.py`` would compose it."""
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return [compose(config_name=recipe, overrides=[*common, *m.split()]) for m in members]


def default_checkpoint(cfgs: list[DictConfig]) -> Path:
    """``<first run_dir's parent>/stacked_<K>runs_<hash of the run dirs>.pt``."""
    dirs = "\n".join(str(c.run_dir) for c in cfgs)
    digest = hashlib.sha1(dirs.encode()).hexdigest()[:10]
    return Path(cfgs[0].run_dir).parent / f"stacked_{len(cfgs)}runs_{digest}.pt"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    own, common = (argv[:argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recipe", choices=sorted(BUILDERS))
    ap.add_argument("--member", action="append", required=True, help="one run's overrides")
    ap.add_argument("--checkpoint", type=Path, help="group checkpoint (default: beside the runs)")
    ap.add_argument("--bf16", nargs="?", const="auto", default="off", choices=BF16_MODES,
                    help="stacked update in bfloat16 autocast: auto (the bare flag) where the CPU has "
                         "bf16 instructions, on always, off (default) never")
    args = ap.parse_args(own)
    problem = broken_yaml(config_folders([*common, *(o for m in args.member for o in m.split())]))
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        cfgs = member_configs(args.recipe, args.member, common)
        for c in cfgs:
            if c.resume:
                raise ConfigError(f"resume={c.resume!r}: a group resumes from its --checkpoint; "
                                  "leave resume unset")
            if c.sac.bf16 != "off":
                raise ConfigError(f"sac.bf16={c.sac.bf16!r} on a member: a group's update is one, so its "
                                  "precision is the group's; allowed: sac.bf16=off with --bf16 auto|on|off")
            if str(c.get("human", {}).get("kind", "")).startswith("web"):
                raise ConfigError(f"human={c.human.kind!r} in a stacked group: every member would wait "
                                  "for people in turn; allowed: synthetic humans (run web labelling alone)")
        checkpoint = args.checkpoint or default_checkpoint(cfgs)
        if checkpoint.is_file():  # a stopped group: its members' folders are theirs to continue
            for c in cfgs:
                last = Path(c.run_dir) / "checkpoints" / "last.pt"
                c.resume = str(last) if last.is_file() else None  # its W&B run continues too
        runs = [BUILDERS[args.recipe](c) for c in cfgs]  # each seeds, then builds its nets
        bf16 = resolve_bf16(args.bf16)
        if args.bf16 == "auto":
            print(f"bf16 auto: {'bf16' if bf16 else 'fp32'} (native bf16: {bf16}; "
                  f"{cpu_record()['model']})", flush=True)
        group = RunGroup(runs, checkpoint, bf16=bf16)
        group.train()
        results = group.finish()
    except (ConfigError, CheckpointError, GroupError, StackedSACError, HydraException,
            OmegaConfBaseException) as err:  # hydra: an unknown key or a bad override
        print(f"error: {err}", file=sys.stderr)
        return 2
    for cfg, result in zip(cfgs, results, strict=True):
        line = summary_line(result) if "lam" in result else (
            f"{result['method']} {result['domain']} seed {result['seed']}: return "
            f"{result['return_mean']:.1f}, success {result['success_rate']:.0%}")
        print(f"{line} ({result['wall_seconds']:.0f} s for the group) -> {cfg.run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
