"""EPS on a TorchRL env that is not a navigation grid: gymnasium's Pendulum, and a person who
believes its joint is stiff with friction, so she expects slow, damped swings.

Her belief and her reward are two plain functions of (observation, action, next observation);
:class:`~eps_torchrl.humans.FunctionalHuman` turns them into a labeler, and the same stages as on
the grids learn what she expects:

    python examples/custom_env.py --frames 20000 --lam 1
"""

from __future__ import annotations

import argparse
import math

import torch
from torch.distributions import Normal
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import GymEnv, StepCounter, TransformedEnv
from torchrl.objectives import SACLoss, SoftUpdate

from eps_torchrl.humans import FunctionalHuman
from eps_torchrl.modules import (
    GaussianDynamics,
    SurrogateReward,
    make_sac_actor,
    make_sac_qvalue,
    observation_range,
)
from eps_torchrl.preferences import (
    EntropySelector,
    ExpectationModel,
    PreferenceLearner,
    QuerySchedule,
    RewardFitter,
    SegmentSampler,
)
from eps_torchrl.transforms import ReshapedReward

G, DT, FRICTION, SPREAD = 10.0, 0.05, 0.3, 0.5  # she believes 30 % of the speed is lost each step


def believed_log_prob(obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    """Her ``log T_H``: Pendulum's own step (g = 10, m = l = 1) with a friction it does not have."""
    theta, speed = torch.atan2(obs[..., 1], obs[..., 0]), obs[..., 2]
    expected = ((1 - FRICTION) * speed + (3 * G / 2 * torch.sin(theta) + 3 * action[..., 0]) * DT).clamp(-8, 8)
    return Normal(expected, SPREAD).log_prob(next_obs[..., 2]).clamp_min(-50.0)  # she is never certain


def task_reward(obs: torch.Tensor, action: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    """Her ``R_H``: Pendulum's own reward (she shares the task, only her belief is biased)."""
    theta = torch.atan2(obs[..., 1], obs[..., 0])
    return -(theta.square() + 0.1 * obs[..., 2].square() + 0.001 * action[..., 0].square())


def train(frames: int = 20_000, lam: float = 1.0, seed: int = 0, queries: int = 1000) -> dict[str, float]:
    """SAC on ``r_A + lam * u^_H``; returns the last episodes' return and her mean step score."""
    torch.manual_seed(seed)
    env = TransformedEnv(GymEnv("Pendulum-v1"), StepCounter())
    env.set_seed(seed)
    rng = observation_range(env)  # (-8, 8): the angular speed's bounds cover cos and sin too
    her = FunctionalHuman(believed_log_prob, task_reward, seed=seed)

    actor = make_sac_actor(3, env.action_spec_unbatched, hidden=(64, 64), obs_range=rng)
    loss = SACLoss(actor, make_sac_qvalue(3, 1, hidden=(64, 64), obs_range=rng), num_qvalue_nets=2,
                   action_spec=env.action_spec_unbatched, delay_qvalue=True)
    loss.make_value_estimator(gamma=0.99)
    optimizer, target = torch.optim.Adam(loss.parameters(), lr=1e-3), SoftUpdate(loss, tau=0.005)

    model = ExpectationModel(SurrogateReward(3, 1, obs_range=rng), GaussianDynamics(3, 1, obs_range=rng),
                             dynamics_steps=10)
    shaping = ReshapedReward(model.surrogate(), lam=lam)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(frames, ndim=1), batch_size=128,
                                    transform=shaping)
    learner = PreferenceLearner(
        buffer, shaping, her, model, sampler=SegmentSampler(buffer, segment_length=10),
        selector=EntropySelector(model.pair_logits), fitter=RewardFitter(epochs=10),
        schedule=QuerySchedule(queries=queries, pairs_per_query=100, candidates=300,
                               query_every=max(frames // 10, 200), start_after=min(1000, frames // 2)))

    collector = Collector(env, actor, frames_per_batch=200, total_frames=frames, init_random_frames=1000,
                          auto_register_policy_transforms=False)
    collected, last = 0, None
    for batch in collector:
        collected += batch.numel()
        buffer.extend(batch)
        learner.step(batch, collected)
        last = batch
        if collected < 1000:
            continue
        for _ in range(batch.numel()):
            out = loss(buffer.sample())
            optimizer.zero_grad(set_to_none=True)
            (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
            optimizer.step()
            target.step()
    collector.shutdown()
    steps = last.reshape(-1)
    return {"return_per_step": steps["next", "reward"].mean().item(),
            "her_score_per_step": her.step_scores(steps.unsqueeze(0)).mean().item(),
            "answers": float(len(learner.dataset)), "frames": float(collected),
            "speed_rms": math.sqrt(steps["observation"][:, 2].square().mean().item())}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20_000)
    ap.add_argument("--lam", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(", ".join(f"{k} {v:.3f}" for k, v in train(args.frames, args.lam, args.seed).items()))
