"""Two opponents that break the paper's assumption that the other agent keeps one policy for a
whole trial.

* ``switch_lane`` blocks the left passing lane, then, at a time drawn per trial, runs over to the
  right lane. A learner that picked "left is blocked, pass right" early in the trial is wrong by
  the time it kicks; the gate has to notice the change within the trial.
* ``block_facing`` blocks the lane of the teammate the passer is turned towards (a reactive
  defender): passing needs a feint.

They follow the simulator's opponent-policy interface by duck typing (this plugin does not import
the simulator plugin): a zero-argument factory of an object with ``reset(world, rng)`` and
``command(world) -> (vx, vy, omega)`` in the world frame, where ``world`` has the attributes of
the simulator's ``WorldView``: ``time``, ``ball``, ``ball_velocity``, ``passer`` (x, y, heading),
``opponent`` (x, y, heading), ``teammate_left``, ``teammate_right``, ``lane_fraction``,
``react_delay``, ``max_speed`` and ``kicked``. All randomness comes from ``rng`` (the
environment's seeded generator), so trials stay reproducible.
"""

from __future__ import annotations

import math
from typing import Any

GAIN = 3.0  #: position error [m] -> velocity [m/s]
TURN_GAIN = 4.0
REACH = 1.0  #: a kicked ball passing closer than this to the guarded point is chased [m]


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def lane_point(world: Any, side: str) -> tuple[float, float]:
    """The point at ``lane_fraction`` of the way from the ball to the ``side`` teammate."""
    mx, my = world.teammate_left if side == "left" else world.teammate_right
    bx, by = world.ball
    f = world.lane_fraction
    return bx + f * (mx - bx), by + f * (my - by)


class LaneBlocker:
    """Go to a point of a passing lane, face the ball, and intercept a kicked ball whose path
    comes within ``REACH`` of the point guarded."""

    def reset(self, world: Any, rng: Any) -> None:
        self.guard: tuple[float, float] | None = None

    def side(self, world: Any) -> str | None:
        """The lane to block now (``"left"``/``"right"``), or ``None`` to stay put."""
        raise NotImplementedError

    def command(self, world: Any) -> tuple[float, float, float]:
        goal = self._intercept(world) if world.kicked else None
        if goal is None:
            side = self.side(world)
            if side is not None:
                goal = self.guard = lane_point(world, side)
        ox, oy, oth = world.opponent
        vx = vy = 0.0
        if goal is not None:
            vx, vy = GAIN * (goal[0] - ox), GAIN * (goal[1] - oy)
            speed = math.hypot(vx, vy)
            if speed > world.max_speed:
                vx, vy = vx * world.max_speed / speed, vy * world.max_speed / speed
        bearing = math.atan2(world.ball[1] - oy, world.ball[0] - ox)
        return vx, vy, TURN_GAIN * _wrap(bearing - oth)

    def _intercept(self, world: Any) -> tuple[float, float] | None:
        bx, by = world.ball
        vx, vy = world.ball_velocity
        speed2 = vx * vx + vy * vy
        if speed2 < 1e-6:
            return None
        gx, gy = self.guard if self.guard is not None else (world.opponent[0], world.opponent[1])
        t = ((gx - bx) * vx + (gy - by) * vy) / speed2
        if t <= 0:
            return None
        px, py = bx + t * vx, by + t * vy
        return (px, py) if math.hypot(px - gx, py - gy) <= REACH else None


class SwitchLane(LaneBlocker):
    """Blocks the left lane, then switches to the right one at a time drawn uniformly from
    ``[switch_after_min, switch_after_max]`` seconds into the trial (after the reaction delay)."""

    first: str = "left"
    switch_after_min: float = 1.0
    switch_after_max: float = 2.5

    def reset(self, world: Any, rng: Any) -> None:
        super().reset(world, rng)
        self.switch_time = float(rng.uniform(self.switch_after_min, self.switch_after_max))

    def side(self, world: Any) -> str | None:
        if world.time < world.react_delay:
            return None
        if world.time < self.switch_time:
            return self.first
        return "right" if self.first == "left" else "left"


class BlockFacing(LaneBlocker):
    """Blocks the lane of the teammate the passer is turned towards (its heading is closer to
    the direction of that teammate than of the other one); keeps its choice for ``hold``
    seconds so that it does not dither."""

    hold: float = 0.5

    def reset(self, world: Any, rng: Any) -> None:
        super().reset(world, rng)
        self.current = "left" if rng.random() < 0.5 else "right"
        self.since = 0.0

    def side(self, world: Any) -> str | None:
        if world.time < world.react_delay:
            return None
        px, py, heading = world.passer
        off = {
            s: abs(_wrap(math.atan2(m[1] - py, m[0] - px) - heading))
            for s, m in (("left", world.teammate_left), ("right", world.teammate_right))
        }
        facing = min(off, key=off.get)
        if facing != self.current and world.time - self.since >= self.hold:
            self.current, self.since = facing, world.time
        return self.current
