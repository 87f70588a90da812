"""The robot loop: a :class:`Drive` and a :class:`Perception` as one robot the trained agent acts
on (:class:`Robot`), and the paper's 27 ternary actions (:class:`TernaryActions`). See
:mod:`modlearn.hardware`."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from modlearn.hardware.contracts import (
    ZERO,
    Actuated,
    BodyVelocity,
    Drive,
    DriveStatus,
    Health,
    LifecycleState,
    Observation,
    Perception,
)


@dataclass(frozen=True)
class TernaryActions:
    """The paper's action space (section 4, Fig. 4(b)): each of (x_d, y_d, w_d) in
    {-1, 0, +1} times the maximum, ``a = 9 * ix + 3 * iy + iw`` with ``i = sign + 1``
    (27 actions; 13 stops)."""

    max_speed: float = 0.8
    max_omega: float = 2.0
    n_actions: ClassVar[int] = 27

    def velocity(self, action: int) -> BodyVelocity:
        if not 0 <= int(action) < 27:
            raise ValueError(f"action {action} not in range(27)")
        ix, rest = divmod(int(action), 9)
        iy, iw = divmod(rest, 3)
        return BodyVelocity((ix - 1) * self.max_speed, (iy - 1) * self.max_speed, (iw - 1) * self.max_omega)


@dataclass
class CycleResult:
    """One control cycle of :class:`Robot`."""

    observation: Observation
    velocity: BodyVelocity
    kick: bool
    status: DriveStatus
    frame_sent: float  #: the robot's clock when the drive's write returned


class Robot:
    """A :class:`Drive` and a :class:`Perception` as one robot the trained agent acts on (the
    robot loop; it is not an :class:`~modlearn.interfaces.Environment`).

    :meth:`cycle` is one read -> update -> write: if the perception is :class:`Actuated`
    (hardware-in-the-loop) it first gets the drive's measured velocity and executed kicks;
    then both read, the caller's ``velocity`` (the agent's action, see :class:`TernaryActions`)
    goes to the drive, with a kick when the observation says the ball is kickable
    (``auto_kick``), and the drive writes. A drive that is DEAD or e-stopped gets zero velocity.
    ``clock`` (default ``time.perf_counter``, the clock of :attr:`Observation.stamp`) gives
    ``now`` when the caller passes none.
    """

    def __init__(self, drive: Drive, perception: Perception, *, auto_kick: bool = True,
                 clock: Callable[[], float] = time.perf_counter) -> None:  # fmt: skip
        self.drive, self.perception, self.auto_kick, self.clock = drive, perception, auto_kick, clock
        self._kicks_seen = 0
        self._last: float | None = None

    @property
    def hil(self) -> bool:
        return isinstance(self.perception, Actuated)

    def start(self) -> None:
        """Configure and activate both (the drive first, so that the wheels are held)."""
        for c in (self.drive, self.perception):
            if c.lifecycle is LifecycleState.UNCONFIGURED:
                c.configure()
        for c in (self.drive, self.perception):
            if c.lifecycle is LifecycleState.INACTIVE:
                c.activate()
        self._kicks_seen = self.drive.status().kicks

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None) -> Observation:
        self._last = None
        self._kicks_seen = self.drive.status().kicks
        return self.perception.reset(seed=seed, options=options)

    def sense(self, now: float | None = None) -> Observation:
        """The read half of a cycle: drive read, actuation of a simulated robot, perception read."""
        now = self.clock() if now is None else now
        dt = 0.0 if self._last is None else now - self._last
        self._last = now
        self.drive.read(now)
        if isinstance(self.perception, Actuated):
            st = self.drive.status()
            kicks = max(0, st.kicks - self._kicks_seen)
            self._kicks_seen = st.kicks
            self.perception.actuate(st.odometry.velocity, kicks, dt)
        self.perception.read(now)
        return self.perception.observe()

    def act(self, observation: Observation, velocity: BodyVelocity, now: float | None = None) -> CycleResult:
        """The write half of a cycle: command the drive and write."""
        status = self.drive.status()
        stopped = status.health is Health.DEAD or status.estop
        if stopped:
            velocity = ZERO
        kick = bool(self.auto_kick and observation.kick_ready and not stopped)
        self.drive.command(velocity, kick=kick)
        self.drive.write(now)
        return CycleResult(observation, velocity, kick, self.drive.status(), self.clock())

    def cycle(self, velocity: BodyVelocity, now: float | None = None) -> CycleResult:
        return self.act(self.sense(now), velocity, now)

    def stop(self) -> None:
        """Stop the wheels and deactivate and clean up both; safe after any fault."""
        errors = []
        try:
            if self.drive.lifecycle is LifecycleState.ACTIVE:
                self.drive.stop()
        except Exception as exc:  # the rest must still run
            errors.append(exc)
        for c in (self.drive, self.perception):
            try:
                c.close()
            except Exception as exc:
                errors.append(exc)
        if errors:
            raise errors[0]


#: the robot loop's former name
RobotEnvironment = Robot
