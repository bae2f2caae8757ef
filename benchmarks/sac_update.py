"""Updates/s of the recipe's SAC updates beside a plain-PyTorch SAC update of the same size.

Both run in this process on the same random batches (batch 256, 2x256 ReLU nets, twin
critics, learned alpha, one Adam, Polyak targets), with torch threads pinned so the two see
the same machine. The plain version is the reference CleanRL-style code written out by hand.
The recipe's two steps are ``sac.updater=torchrl`` (TorchRL's SACLoss) and ``stacked`` (the
same losses as batched matmuls with fused Adam, a lone run's default on the navigation domains).

    python benchmarks/sac_update.py [--updates 300] [--threads 1] [--compile aot_eager inductor]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

from eps_torchrl.envs import make_navigation
from eps_torchrl.training import SACUpdater, make_sac_loss
from eps_torchrl.training.stacked_sac import FusedSACUpdater
from eps_torchrl.utils.cpu import cpu_record

OBS, ACT, HID, BATCH = 2, 2, 256, 256


def mlp(i: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, HID), nn.ReLU(), nn.Linear(HID, HID), nn.ReLU(),
                         nn.Linear(HID, o))


class PlainSAC:
    """Textbook SAC update in plain PyTorch (the baseline)."""

    def __init__(self, gamma: float = 0.99, tau: float = 0.005, lr: float = 3e-4) -> None:
        self.actor = mlp(OBS, 2 * ACT)
        self.q = nn.ModuleList([mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)])
        self.q_target = nn.ModuleList([mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)])
        self.q_target.load_state_dict(self.q.state_dict())
        self.log_alpha = nn.Parameter(torch.zeros(()))
        params = [*self.actor.parameters(), *self.q.parameters(), self.log_alpha]
        self.opt = torch.optim.Adam(params, lr=lr)
        self.gamma, self.tau, self.target_entropy = gamma, tau, -float(ACT)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw_scale = self.actor(obs).chunk(2, -1)
        scale = nn.functional.softplus(raw_scale) + 1e-4
        u = loc + scale * torch.randn_like(loc)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - loc) / scale) ** 2 - scale.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - (2 * (math.log(2) - u - nn.functional.softplus(-2 * u))).sum(-1)
        return a, logp

    def update(self, b: dict[str, torch.Tensor]) -> None:
        alpha = self.log_alpha.exp()
        with torch.no_grad():
            a2, logp2 = self.sample(b["next_obs"])
            x2 = torch.cat([b["next_obs"], a2], -1)
            q2 = torch.min(self.q_target[0](x2), self.q_target[1](x2)).squeeze(-1)
            y = b["reward"] + self.gamma * (1 - b["done"]) * (q2 - alpha.detach() * logp2)
        x = torch.cat([b["obs"], b["action"]], -1)
        loss_q = sum(((q(x).squeeze(-1) - y) ** 2).mean() for q in self.q)
        a, logp = self.sample(b["obs"])
        xa = torch.cat([b["obs"], a], -1)
        for p in self.q.parameters():
            p.requires_grad_(False)
        qa = torch.min(self.q[0](xa), self.q[1](xa)).squeeze(-1)
        for p in self.q.parameters():
            p.requires_grad_(True)
        loss_pi = (alpha.detach() * logp - qa).mean()
        loss_alpha = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.opt.zero_grad(set_to_none=True)
        (loss_q + loss_pi + loss_alpha).backward()
        self.opt.step()
        with torch.no_grad():
            for p, pt in zip(self.q.parameters(), self.q_target.parameters(), strict=True):
                pt.lerp_(p, self.tau)


def random_batches(n: int, seed: int = 0) -> list[TensorDict]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(n):
        obs = 1 + 5 * torch.rand(BATCH, OBS, generator=g)
        done = torch.rand(BATCH, 1, generator=g) < 0.05
        out.append(TensorDict({
            "observation": obs, "action": 2 * torch.rand(BATCH, ACT, generator=g) - 1,
            "next": {"observation": obs + 0.1 * torch.randn(BATCH, OBS, generator=g),
                     "reward": torch.randn(BATCH, 1, generator=g), "done": done,
                     "terminated": done},
        }, batch_size=[BATCH]))
    return out


def time_it(fn, batches, warmup: int) -> float:
    for b in batches[:warmup]:
        fn(b)
    t0 = time.perf_counter()
    for b in batches[warmup:]:
        fn(b)
    return (len(batches) - warmup) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds; best of each kept")
    ap.add_argument("--compile", nargs="*", default=[], metavar="BACKEND",
                    help="also time the recipe update compiled with these torch.compile backends")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/sac_update.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    batches = random_batches(args.updates + args.warmup)
    plain_batches = [{"obs": b["observation"], "action": b["action"],
                      "next_obs": b["next", "observation"], "reward": b["next", "reward"][:, 0],
                      "done": b["next", "done"][:, 0].float()} for b in batches]
    spec = make_navigation("d1").action_spec_unbatched
    plain = PlainSAC()
    recipe = SACUpdater(make_sac_loss(OBS, spec, obs_range=(-1.0, 1.0)))
    # the lone run's default step
    stacked = FusedSACUpdater(SACUpdater(make_sac_loss(OBS, spec, obs_range=(-1.0, 1.0))))
    candidates = {"plain_pytorch": (plain.update, plain_batches), "torchrl_recipe": (recipe, batches),
                  "stacked_recipe": (stacked, batches)}
    compile_seconds = {}
    for backend in args.compile:
        compiled = SACUpdater(make_sac_loss(OBS, spec, obs_range=(-1.0, 1.0)), compile=backend)
        t0 = time.perf_counter()
        for b in batches[:3]:
            compiled(b)
        compile_seconds[backend] = round(time.perf_counter() - t0, 1)
        candidates[f"torchrl_recipe_{backend}"] = (compiled, batches)
    best = {k: 0.0 for k in candidates}
    for _ in range(args.rounds):  # alternate so machine noise hits every candidate alike
        for name, (fn, data) in candidates.items():
            best[name] = max(best[name], time_it(fn, data, args.warmup))
    result = {
        "cpu": cpu_record(), "threads": args.threads, "batch": BATCH, "hidden": [HID, HID],
        "updates_per_s": {k: round(v, 1) for k, v in best.items()},
        "ratio_vs_plain": {k: round(v / best["plain_pytorch"], 3) for k, v in best.items()
                           if k != "plain_pytorch"},
        "compile_seconds": compile_seconds,
    }
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
