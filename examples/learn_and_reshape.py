"""Learn what a person expects from her preferences, and reshape the task reward with it.

The parts EPS is made of, composed by hand: the agent's model of its own dynamics T^_A and the
surrogate reward u^_H inside the expectation preference model, fitted to her answers, and the
replay-buffer transform that gives SAC r_A + lam * u_norm. Run: python examples/learn_and_reshape.py
"""

from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from eps_torchrl.envs import make_navigation
from eps_torchrl.humans import make_human
from eps_torchrl.modules import GaussianDynamics, SurrogateReward, observation_range
from eps_torchrl.preferences import ExpectationModel, RewardFitter
from eps_torchrl.transforms import ReshapedReward

env = make_navigation("d1", batch_size=512, seed=0, exploring_starts=1.0)
her = make_human("d1")                                   # believes the agent wobbles near the pit
steps = env.rollout(10, break_when_any_done=False)       # [512, 10] transitions, random actions
rng = observation_range(env)                             # (0, 7): positions on the grid
model = ExpectationModel(SurrogateReward(2, 2, obs_range=rng),                       # u^_H
                         GaussianDynamics(2, 2, obs_range=rng, walls=env.layout.wall_mask()),  # T^_A
                         dynamics_steps=500)
model.observe(steps, seed=0)                             # T^_A first: her answers are read through it
pairs = model.prepare(steps.reshape(256, 2, 10))         # 256 pairs of 10-step segments
answers = her.label(pairs)["label"]                      # 1, 0 or 0.5 (equally good)
RewardFitter(epochs=30, lr=3e-4)(model, pairs, answers, seed=0)
shaping = ReshapedReward(model.surrogate(), lam=1.0)     # r_A + lam * u_norm, made at sample time
buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000, ndim=2), transform=shaping)
buffer.extend(steps)
shaping.refit(TensorDictReplayBuffer(storage=buffer.storage).sample(4096))  # the normaliser
print(buffer.sample(256)["next", "reward"].shape)        # SAC samples r~ from here
