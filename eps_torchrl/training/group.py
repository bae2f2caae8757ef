"""Several recipe runs trained in one process in lockstep, their SAC updates stacked into one step.

Each member is built exactly as its recipe builds it (its own env, collector, buffer, preference learner,
logger, run directory and outputs); only the SAC step is shared, as one
:class:`StackedSACUpdater` call for all members. The group checkpoint is one file, written
atomically, holding every member's full state, so a stopped group resumes where it was. Each
member's ``checkpoints/last.pt`` is written beside it as a plain recipe checkpoint (what
``load_trained_actor`` and a lone ``resume=`` read).

The members draw from the process's shared random generators, so a member is reproducible
within its group (same members, same order) but not bitwise equal to the same run alone. Its
initial networks are the ones it would have alone: each member is built right after its seeding.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from eps_torchrl.training.loop import Run, restore_rng_states, sample_batches, update_metrics
from eps_torchrl.training.phase_clock import PhaseClock
from eps_torchrl.training.run import BuiltRun
from eps_torchrl.training.run_folder import remove_stale_temporaries
from eps_torchrl.training.stacked_sac import FusedSACUpdater, StackedSACUpdater
from eps_torchrl.utils.atomic import atomic_write
from eps_torchrl.utils.cpu import warn_if_bf16_is_slow

SCHEDULE = ("frames", "frames_per_batch", "init_random_frames", "updates_per_frame", "eval_every",
            "checkpoint_every")


def absorb_and_learn(run: Run, batch, clock: PhaseClock | None = None) -> dict[str, float]:
    """A member's steps before the update, as its recipe takes them: store, then its preference
    learner (each timed into ``clock``'s "store" and "preferences" when one is given)."""
    clock = clock or PhaseClock()
    with clock("store"):
        metrics = run.absorb(batch)
    if run.preferences is not None:
        with clock("preferences"):
            metrics.update(run.preferences.step(batch, run.frames))
    return metrics


class GroupError(ValueError):
    """The runs cannot train as one group (different schedules, shared run directories)."""


class RunGroup:
    """Trains ``runs`` in lockstep with one stacked SAC update; ``train()`` then ``finish()``.

    Args:
        runs: built recipe runs (each recipe's ``build``) with the same
            schedule; their own ``resume=`` is not used (the group checkpoint is).
        checkpoint: the group checkpoint file; if it exists, training resumes from it.
        bf16: the stacked update's forward in CPU bfloat16 autocast (warns on a CPU without
            bf16 instructions, where it is slower; ``eps_torchrl.utils.cpu.resolve_bf16``).
        presample: draw a member's batches for all the updates after one collection in one
            buffer call (uniform with replacement, so the same distribution as one call per
            update, but a different random stream; one call costs a lone run's sampling
            overhead once instead of n times). ``False`` samples as a lone run does.
        fused_adam: the stacked step's Adam as PyTorch's fused kernel (cheaper, last-bit
            rounding differs). With ``presample=False`` and ``fused_adam=False`` a group of one
            is its run alone bit for bit.

    The group's ``clock`` attribute sums its wall time by phase
    (:mod:`eps_torchrl.training.phase_clock`); eval.json's ``stacked_group.phase_seconds``
    records it, so the time above the SAC step is known from the run itself.
    """

    def __init__(self, runs: Sequence[BuiltRun], checkpoint: str | Path, bf16: bool = False,
                 presample: bool = True, fused_adam: bool = True) -> None:
        if not runs:
            raise GroupError("runs is empty; a group needs at least one run")
        self.runs, self.checkpoint, self.bf16, self.presample = list(runs), Path(checkpoint), bf16, presample
        self.fused_adam = fused_adam
        warn_if_bf16_is_slow(bf16)
        self.members = [r.run for r in self.runs]
        for t in self.members:  # the group's step replaces a member's own stacked step of one
            if isinstance(t.updater, FusedSACUpdater):
                t.updater = t.updater.inner
        dirs = [str(t.run_dir.resolve()) for t in self.members]
        if len(set(dirs)) != len(dirs):
            raise GroupError(f"members share a run_dir ({dirs}); each run needs its own")
        first = asdict(self.members[0].settings)
        for t in self.members[1:]:
            other = asdict(t.settings)
            for key in SCHEDULE:
                if other[key] != first[key]:
                    raise GroupError(f"{t.run_dir} has {key}={other[key]!r} but {self.members[0].run_dir} "
                                     f"has {key}={first[key]!r}; stacked runs share one schedule")
        self.stacked: StackedSACUpdater | None = None
        self.clock = PhaseClock()
        self.clock_from_frames = 0  # > 0: resumed from a checkpoint written before groups kept a clock

    # ------------------------------------------------------------------ training
    def train(self) -> None:
        """Trains every member to the budget (resuming from the group checkpoint if it exists)."""
        # a group killed inside its checkpoint's atomic write left the temporary beside it
        remove_stale_temporaries(self.checkpoint.parent, f".{self.checkpoint.name}.*.tmp")
        if self.checkpoint.exists():
            self._resume(load_checkpoint(self.checkpoint))
        self.stacked = StackedSACUpdater([t.updater for t in self.members], bf16=self.bf16,
                                         fused_adam=self.fused_adam)
        lead = self.members[0]
        bar = tqdm(total=lead.settings.frames, initial=lead.frames, unit="f", dynamic_ncols=True,
                   desc=f"frames ({len(self.members)} runs)", mininterval=2.0)
        start = time.perf_counter() - lead.wall_seconds
        collectors = [iter(t.collector) for t in self.members] if not lead.done else []
        clock = self.clock
        while collectors and not lead.done:
            with clock("collect"):
                batches = [next(c) for c in collectors]
            metrics = [absorb_and_learn(t, b, clock) for t, b in zip(self.members, batches, strict=True)]
            for k, m in enumerate(self._update(batches)):
                metrics[k].update(m)
            with clock("write_back"):
                for k, t in enumerate(self.members):  # the acting policies follow the update
                    self.stacked.write_back(k, t.updater, optimizer_state=False)
            wall = time.perf_counter() - start
            with clock("log_and_evaluate"):
                for t, m in zip(self.members, metrics, strict=True):
                    t.record(m, wall_seconds=wall)
            if any([t.checkpoint_due() for t in self.members]):  # a list: every schedule advances
                with clock("checkpoint"):
                    self.save()
            bar.update(batches[0].numel())
            bar.set_postfix(ret="/".join(f"{t.history[-1]['return_mean']:.0f}" if t.history else "-"
                                         for t in self.members))
        bar.close()
        for t in self.members:
            t.collector.shutdown()

    def _update(self, batches: Sequence) -> list[dict[str, float]]:
        due = {t.updates_due(b) for t, b in zip(self.members, batches, strict=True)}
        if len(due) != 1:
            raise GroupError(f"members are due different numbers of updates {sorted(due)}")
        n = due.pop()
        if n <= 0:
            return [{} for _ in self.members]
        clock = self.clock
        total: torch.Tensor | float = 0.0  # becomes a [K, metrics] tensor on the update's device
        if self.presample:
            with clock("sample"):
                drawn = [sample_batches(t.buffer, n) for t in self.members]
            with clock("sac_step"):
                for i in range(n):
                    total = total + self.stacked([d[i] for d in drawn])
        else:
            for _ in range(n):
                with clock("sample"):
                    drawn = [t.buffer.sample() for t in self.members]
                with clock("sac_step"):
                    total = total + self.stacked(drawn)
        for t in self.members:
            t.updates += n
        with clock("sac_step"):  # the metrics' .tolist() waits for a GPU's queued steps
            return [update_metrics(row) for row in total / n]

    # ------------------------------------------------------------------ checkpoints
    def save(self) -> Path:
        """Writes the group checkpoint (atomically), then each member's own ``last.pt``."""
        for k, t in enumerate(self.members):
            self.stacked.write_back(k, t.updater)
        states = [t.state_dict() for t in self.members]
        save_checkpoint({"run_dirs": [str(t.run_dir) for t in self.members], "members": states,
                         "phase_seconds": self.clock.state_dict(),
                         "phase_clock_from_frames": self.clock_from_frames}, self.checkpoint)
        for t, state in zip(self.members, states, strict=True):
            save_checkpoint(state, t.checkpoint_path)
        return self.checkpoint

    def _resume(self, state: dict[str, Any]) -> None:
        saved = state.get("run_dirs")
        # the same folders named another way (absolute against relative, ./x against x) match
        ours = [t.run_dir.resolve() for t in self.members]
        if not isinstance(saved, list) or [Path(d).resolve() for d in saved] != ours:
            raise CheckpointError(f"group checkpoint {str(self.checkpoint)!r} holds runs {saved} but "
                                  f"this group has {[str(t.run_dir) for t in self.members]}")
        for run, member in zip(self.runs, state["members"], strict=True):
            run.run.resume(member, must_match=run.must_match)
        # every member saved the same process-wide generators; set them once more after all loads
        restore_rng_states(state["members"][-1])
        if "phase_seconds" in state:
            self.clock.load_state_dict(state["phase_seconds"])
            self.clock_from_frames = int(state.get("phase_clock_from_frames", 0))
        else:  # written before groups kept a clock: the split covers the frames from here on
            self.clock_from_frames = self.members[0].frames

    # ------------------------------------------------------------------ outputs
    def finish(self) -> list[dict[str, Any]]:
        """Closes every member and writes its outputs; eval.json records the group it trained in."""
        results = []
        lead = self.members[0]
        group = {"members": len(self.runs), "bf16": self.bf16, "presample": self.presample,
                 "fused_adam": self.fused_adam, "checkpoint": str(self.checkpoint),
                 "wall_seconds": round(lead.wall_seconds, 2),
                 "phase_seconds": self.clock.split(lead.wall_seconds),
                 "phase_clock_from_frames": self.clock_from_frames}
        for run in self.runs:
            run.close()
            result = {**run.finish(), "sac_updater": "stacked", "sac_bf16": self.bf16, "stacked_group": group}
            text = (json.dumps(result, indent=2) + "\n").encode()
            atomic_write(run.run.run_dir / "eval.json", lambda f, text=text: f.write(text))
            results.append(result)
        return results

