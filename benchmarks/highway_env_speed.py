"""Steps/s of the braking scenario beside highway-env's stock ``highway-fast-v0``, in one run.

Both get the same road (3 lanes), the same number of cars (ego + 5), the same simulation and
decision frequencies and episode length; random meta-actions, reset at episode end. A third
row runs our scenario with the stock pandas ``Kinematics`` observation to show where the gain
comes from. Rounds alternate between the envs so a noisy machine hurts all of them alike.

    python benchmarks/highway_env_speed.py [--seconds 5] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import highway_env  # noqa: F401  (registers highway-fast-v0)
import numpy as np

from eps_torchrl.envs.highway import make_highway

SHARED = {"lanes_count": 3, "simulation_frequency": 10, "policy_frequency": 2, "duration": 15}


def make_envs() -> dict[str, gym.Env]:
    """The three envs compared, configured alike."""
    stock = gym.make("highway-fast-v0", config={**SHARED, "vehicles_count": 5}).unwrapped
    ours = make_highway("sleet", vehicles_count=4, **SHARED)  # + the lead car = 5 others
    ours_pandas = make_highway("sleet", vehicles_count=4, **SHARED,
                               observation={"type": "Kinematics", "vehicles_count": 5,
                                            "features": ["presence", "x", "y", "vx", "vy"]})
    return {"highway-fast-v0": stock, "braking (numpy obs)": ours, "braking (stock obs)": ours_pandas}


def steps_per_s(env: gym.Env, seconds: float, seed: int) -> float:
    """Env steps per second with random actions, resetting at episode end."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
        steps += 1
        if terminated or truncated:
            env.reset(seed=seed + steps)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="seconds per env per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default="benchmarks/results/highway_env_speed.json")
    args = parser.parse_args()
    envs = make_envs()
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for r in range(args.rounds):
        for name, env in envs.items():
            rates[name].append(steps_per_s(env, args.seconds, seed=r))
    base = float(np.median(rates["highway-fast-v0"]))
    result = {"config": {**SHARED, "cars": 6, "seconds": args.seconds, "rounds": args.rounds},
              "steps_per_s": {k: float(np.median(v)) for k, v in rates.items()},
              "ratio_vs_highway_fast": {k: float(np.median(v)) / base for k, v in rates.items()}}
    for name in envs:
        print(f"{name:24s} {result['steps_per_s'][name]:8.1f} steps/s  "
              f"{result['ratio_vs_highway_fast'][name]:.2f}x highway-fast-v0")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
