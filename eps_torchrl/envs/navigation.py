"""The batched navigation env: N independent agents stepped with tensor ops, as a TorchRL EnvBase.

The env is stateless between calls: the position and step count travel in the tensordict,
so a rollout can be stored, resumed or replayed from any step. Its only state is the random
generator, which :meth:`NavigationEnv.rng_state` exposes for exact checkpoints.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from eps_torchrl.envs.world import NavigationWorld

OBS = "observation"
STEP_COUNT = "step_count"
SUCCESS = "success"
PIT = "pit"


class NavigationEnv(EnvBase):
    """A batch of navigation agents in one domain.

    Args:
        world: layout + motion model (see :class:`~eps_torchrl.envs.world.NavigationWorld`).
        batch_size: number of independent envs.
        seed: seed of the env's own generator (start jitter and motion noise).
        device: where every tensor lives.
        exploring_starts: probability that an episode starts anywhere on the free floor
            instead of the start cell (a training aid; keep 0 for evaluation).

    Examples:
        >>> from eps_torchrl.envs import make_navigation
        >>> env = make_navigation("d1", batch_size=4, seed=0)
        >>> td = env.rollout(10)
        >>> td["next", "observation"].shape
        torch.Size([4, 10, 2])
    """

    batch_locked = True
    FAILURE_KEY = "pit"  # the flag evaluation counts as a failure

    def __init__(
        self,
        world: NavigationWorld,
        batch_size: int = 1,
        seed: int = 0,
        device: torch.device | str = "cpu",
        exploring_starts: float = 0.0,
    ) -> None:
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size={batch_size!r} must be a positive integer")
        if not 0.0 <= exploring_starts <= 1.0:
            raise ValueError(f"exploring_starts={exploring_starts!r} must be in [0, 1]")
        self.exploring_starts = float(exploring_starts)
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.world = world.to(self.device)
        self.layout = world.layout
        self._rng = torch.Generator(device=self.device)
        self._make_specs()
        self.set_seed(seed)

    @property
    def horizon(self) -> int:
        """Steps in one episode."""
        return self.layout.horizon

    def _make_specs(self) -> None:
        n, size = self.batch_size, self.layout.size
        flag = lambda: Binary(n=1, shape=(*n, 1), dtype=torch.bool, device=self.device)
        self.observation_spec = Composite(
            {
                OBS: Bounded(0.0, float(size), shape=(*n, 2), device=self.device),
                STEP_COUNT: Bounded(0, self.layout.horizon, shape=(*n, 1), dtype=torch.int64,
                                    device=self.device),
                SUCCESS: flag(),
                PIT: flag(),
            },
            shape=n,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(*n, 2), device=self.device)
        self.reward_spec = Unbounded(shape=(*n, 1), device=self.device)
        self.full_done_spec = Composite(
            done=flag(), terminated=flag(), truncated=flag(), shape=n, device=self.device
        )

    # ------------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        # Fresh values for every env; EnvBase keeps the old ones where "_reset" is False.
        n = self.batch_size[0]
        pos = self.world.reset_positions(n, self._rng, self.exploring_starts)
        false = torch.zeros((n, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                OBS: pos,
                STEP_COUNT: torch.zeros((n, 1), dtype=torch.int64, device=self.device),
                SUCCESS: false, PIT: false.clone(),
                "done": false.clone(), "terminated": false.clone(), "truncated": false.clone(),
            },
            batch_size=self.batch_size, device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        pos, steps = tensordict[OBS], tensordict[STEP_COUNT] + 1
        out = self.world.step(pos, tensordict["action"], self._rng)
        terminated = (out.at_goal | out.in_pit).unsqueeze(-1)
        truncated = (steps >= self.layout.horizon) & ~terminated
        return TensorDict(
            {
                OBS: out.next_pos,
                STEP_COUNT: steps,
                SUCCESS: out.at_goal.unsqueeze(-1),
                PIT: out.in_pit.unsqueeze(-1),
                "reward": out.reward.unsqueeze(-1),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=self.batch_size, device=self.device,
        )

    def _step_and_maybe_reset(
        self, tensordict: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        """One step, the next root and the reset of the envs that finished, in one pass.

        Gives the same data as TorchRL's generic ``EnvBase._step_and_maybe_reset`` (step,
        ``step_mdp``, then a masked reset merged key by key), which the tests pin. Written by
        hand because that generic path costs more than the dynamics themselves at large
        batch (``benchmarks/env_throughput.py``); hooks, a tensordict on another device or one
        that already holds ``"next"`` take the generic path.
        """
        hooks = getattr(self, "_post_step_mdp_hooks", None) is not None
        if hooks or tensordict.device != self.device or "next" in tensordict.keys():
            return super()._step_and_maybe_reset(tensordict)
        nxt = self._step(tensordict)
        tensordict.set("next", nxt)
        root = tensordict.exclude("next", "_reset", "reward").clone(recurse=False)  # new nodes, same tensors
        own = nxt.exclude("reward")
        col = own["done"]  # [n, 1]
        done = col.squeeze(-1)
        if not done.any():
            return tensordict, root.update(own)
        if not done.all():
            # TorchRL pads the keys a reset does not write (the action, policy outputs) with
            # zeros in the envs it resets, and leaves them alone when every env resets.
            owned = set(own.keys())
            for key in root.keys(True, True):
                if key not in owned:
                    value = root[key]
                    root.set(key, value.masked_fill(done.view(-1, *[1] * (value.dim() - 1)), 0))
        start = self.world.reset_positions(self.batch_size[0], self._rng, self.exploring_starts)
        own.set(OBS, torch.where(col, start, own[OBS]))
        own.set(STEP_COUNT, own[STEP_COUNT].masked_fill(col, 0))
        for key in (SUCCESS, PIT, "done", "terminated", "truncated"):
            own.set(key, own[key] & ~col)
        return tensordict, root.update(own)

    def _set_seed(self, seed: int | None) -> None:
        self._rng.manual_seed(int(seed) if seed is not None else torch.seed())

    # ------------------------------------------------------------------ checkpoint support
    def rng_state(self) -> torch.Tensor:
        """The env generator's state (for exact resume)."""
        return self._rng.get_state()

    def set_rng_state(self, state: torch.Tensor) -> None:
        """Restores a state from :meth:`rng_state`."""
        self._rng.set_state(state)
