"""Vehicles of the braking scenario: an ego whose braking depends on road friction, a lead that brakes.

highway-env has no friction parameter (its vehicles brake as hard as their controller asks),
so the ego here bounds and lags its realised acceleration by the road's friction. It also
integrates, beside the real motion, the speed a dry road would have given for the same
meta-action: what a rater who learned to drive on a dry road expects to see.
"""

from __future__ import annotations

from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import MDPVehicle


class FrictionVehicle(MDPVehicle):
    """An ego vehicle whose acceleration is bounded by ``friction`` and lags by ``lag`` seconds.

    On a dry road (``friction=1``, ``lag=0``) it behaves as highway-env's ``MDPVehicle`` with
    braking bounded at ``BRAKE_MAX``; on sleet (e.g. 0.35, 0.4 s) braking bites far less.
    """

    ACCEL_MAX = 5.0  # [m/s^2] on a dry road
    BRAKE_MAX = 8.0  # [m/s^2] on a dry road
    # A firmer speed controller than highway-env's 0.6 s, so one SLOWER (5 m/s) is done within
    # a 0.5 s decision on a dry road and an emergency stop is possible there.
    TAU_ACC = 0.25  # [s]
    KP_A = 1 / TAU_ACC

    def __init__(self, road, position, heading: float = 0.0, speed: float = 0.0,
                 friction: float = 1.0, lag: float = 0.0, **kwargs) -> None:
        if not friction > 0:
            raise ValueError(f"friction={friction} must be > 0 (1 is a dry road, ~0.35 sleet)")
        if lag < 0:
            raise ValueError(f"lag={lag} must be >= 0 seconds")
        super().__init__(road, position, heading, speed, **kwargs)
        self.friction, self.lag = float(friction), float(lag)
        self.realised_acceleration = 0.0
        self.dry_speed = float(speed)  # the speed a dry road would give for this step's action

    def act(self, action: dict | str | None = None) -> None:
        if action is not None:  # a new decision: the dry-road expectation starts from here
            self.dry_speed = float(self.speed)
        super().act(action)

    def _bounded(self, command: float, friction: float) -> float:
        return min(max(float(command), -self.BRAKE_MAX * friction), self.ACCEL_MAX * friction)

    def step(self, dt: float) -> None:
        if not self.crashed:
            bounded = self._bounded(self.action["acceleration"], self.friction)
            blend = 1.0 if self.lag == 0 else min(1.0, dt / self.lag)
            self.realised_acceleration += (bounded - self.realised_acceleration) * blend
            # a car does not reverse by braking
            self.action["acceleration"] = max(self.realised_acceleration, -self.speed / dt)
            dry_command = self.KP_A * (self.target_speed - self.dry_speed)
            self.dry_speed = max(0.0, self.dry_speed + self._bounded(dry_command, 1.0) * dt)
        super().step(dt)


class BrakingLeadVehicle(IDMVehicle):
    """An IDM car that keeps its lane and, at ``brake_at`` seconds, brakes hard to ``final_speed``."""

    def __init__(self, road, position, heading: float = 0.0, speed: float = 0.0,
                 brake_at: float = 3.0, deceleration: float = 6.0, final_speed: float = 0.0,
                 **kwargs) -> None:
        if not deceleration > 0:
            raise ValueError(f"lead deceleration={deceleration} must be > 0 m/s^2")
        super().__init__(road, position, heading, speed, enable_lane_change=False, **kwargs)
        self.brake_at, self.deceleration, self.final_speed = brake_at, deceleration, final_speed
        self.target_speed = speed
        self.clock = 0.0  # IDM's own timer starts at a position-dependent phase, so keep ours

    @property
    def braking(self) -> bool:
        return self.clock >= self.brake_at

    def act(self, action: dict | str | None = None) -> None:
        super().act(action)
        if self.braking and not self.crashed:
            self.action["acceleration"] = -self.deceleration if self.speed > self.final_speed else 0.0

    def step(self, dt: float) -> None:
        super().step(dt)
        self.clock += dt
        if self.braking:
            self.speed = max(self.speed, self.final_speed)
