"""EPS composed by hand on a layout of your own, with a human bias of your own.

The robot wades a ford as surely as it walks the floor; she believes the current sweeps it off
course, so she expects it to take the bridge. Built from TorchRL's Collector, replay buffer,
SACLoss and SoftUpdate and this package's public parts, in the order Algorithm 1 uses them:

    python examples/compose_eps.py                # learned EPS, lambda 2
    python examples/compose_eps.py --lam 0        # SAC on the task reward alone
    python examples/compose_eps.py --unbiased     # she knows the ford: EPS should match SAC
"""

from __future__ import annotations

import argparse

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import SACLoss, SoftUpdate

from eps_torchrl.envs import Layout, make_navigation
from eps_torchrl.evaluation import episode_metrics, episode_paths, run_episodes
from eps_torchrl.evaluation.measures import explicability
from eps_torchrl.humans import make_human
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
    Labeler,
    PreferenceLearner,
    QuerySchedule,
    RewardFitter,
    SegmentSampler,
)
from eps_torchrl.transforms import ReshapedReward

# A 7x7 grid (border walls): a wall at x = 3 with a ford across y = 2..4 and a bridge at y = 5.
FORD = Layout.from_dict({
    "name": "ford", "size": 7, "start": [1, 3], "goal": {"x": [5, 5], "y": [3, 3]}, "pit": None,
    "walls": [{"x": [3, 3], "y": [1, 1]}],
    "terrain": [{"name": "ford", "x": [3, 3], "y": [2, 4], "speed_factor": 1.0, "noise": 0.05}],
    "horizon": 14, "v_max": 1.0,
})
SWEPT_AWAY = {"terrain": {"ford": {"speed_factor": 0.6, "noise": 0.6}}}  # what she believes of the ford


def train(frames: int = 4000, lam: float = 2.0, unbiased: bool = False, seed: int = 0,
          eval_episodes: int = 20, labeler: Labeler | None = None) -> dict[str, float]:
    """Trains EPS (``lam=0``: SAC) on FORD; returns the evaluation's metrics and her explicability.
    ``labeler``: who answers (default: the synthetic human; ``examples/people.py``: people)."""
    torch.manual_seed(seed)
    env = make_navigation(FORD, batch_size=4, seed=seed, exploring_starts=0.5)
    her = (make_human(FORD, "unbiased", seed=seed) if unbiased
           else make_human(FORD, belief=SWEPT_AWAY, seed=seed))
    rng = observation_range(env)  # (0, 7): positions on the grid

    # SAC, as TorchRL builds it: TanhNormal actor, twin Q critics, learned alpha.
    actor = make_sac_actor(2, env.action_spec_unbatched, hidden=(64, 64), obs_range=rng)
    loss = SACLoss(actor, make_sac_qvalue(2, 2, hidden=(64, 64), obs_range=rng), num_qvalue_nets=2,
                   action_spec=env.action_spec_unbatched, delay_qvalue=True)
    loss.make_value_estimator(gamma=0.99)
    optimizer, target = torch.optim.Adam(loss.parameters(), lr=1e-3), SoftUpdate(loss, tau=0.005)

    # Her expectations: u^_H read through T^_A (the agent's own dynamics, censored by the walls).
    model = ExpectationModel(SurrogateReward(2, 2, members=1, obs_range=rng),
                             GaussianDynamics(2, 2, obs_range=rng, walls=FORD.wall_mask()), dynamics_steps=10)
    # r~ = r_A + lam * u_norm, made at every sample; u_norm <= r_A since her R_H is the task's.
    shaping = ReshapedReward(model.surrogate(), lam=lam, bound="task_reward")
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(20_000, ndim=2), batch_size=128,
                                    transform=shaping)  # [time, env]: segments can be sliced
    learner = PreferenceLearner(
        buffer, shaping, labeler or her, model, sampler=SegmentSampler(buffer, segment_length=6),
        selector=EntropySelector(model.pair_logits), fitter=RewardFitter(epochs=10, lr=1e-3),
        schedule=QuerySchedule(queries=600, pairs_per_query=100, candidates=300, query_every=400,
                               start_after=400))

    collector = Collector(env, actor, frames_per_batch=100, total_frames=frames, init_random_frames=400,
                          auto_register_policy_transforms=False)
    collected = 0
    for batch in collector:  # collect -> store -> learn her expectations -> SAC updates on r~
        collected += batch.numel()
        buffer.extend(batch)  # u^_H stored with each transition
        if lam > 0:
            learner.step(batch, collected)  # fit T^_A; every 400 frames: query, label, refit u^_H
        if collected < 400:
            continue
        for _ in range(batch.numel()):
            out = loss(buffer.sample())
            optimizer.zero_grad(set_to_none=True)
            (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
            optimizer.step()
            target.step()
    collector.shutdown()

    episodes = run_episodes(make_navigation(FORD, batch_size=eval_episodes, seed=12345), actor, FORD.horizon)
    judge = make_human(FORD, belief=SWEPT_AWAY)  # explicability always under the biased belief
    bridge = sum(bool((p[:, 1] >= 5).any()) for p in episode_paths(episodes)) / eval_episodes
    return {**episode_metrics(episodes), "explicability": explicability(judge, episodes)["explicability"],
            "bridge_rate": bridge, "answers": float(len(learner.dataset))}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4000)
    ap.add_argument("--lam", type=float, default=2.0)
    ap.add_argument("--unbiased", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    result = train(args.frames, args.lam, args.unbiased, args.seed)
    print(", ".join(f"{k} {v:.2f}" for k, v in result.items() if k in (
        "success_rate", "return_mean", "explicability", "bridge_rate", "answers")))
