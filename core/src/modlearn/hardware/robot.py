"""The robot loop: a :class:`Drive` and a :class:`Perception` as one robot the trained agent acts
on (:class:`Robot`), and how a task's actions drive it (:class:`ActionMap`, which a
:class:`Drivable` environment gives). See :mod:`modlearn.hardware`."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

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
class ActionMap:
    """How a task's discrete actions drive a robot: action ``a`` commands the body velocity
    ``velocities[a]`` (robot frame), held as the task's ``step`` holds it: until the sensed state
    changes, at most ``hold_max_frames`` camera frames (1: a decision every frame).

    Raises ``ValueError`` on no actions, a non-finite velocity or ``hold_max_frames < 1``.
    """

    velocities: tuple[BodyVelocity, ...]
    hold_max_frames: int = 1

    def __post_init__(self) -> None:
        if not self.velocities:
            raise ValueError("an action map needs at least one action")
        if not all(isinstance(v, BodyVelocity) and v.is_finite() for v in self.velocities):
            raise ValueError("every action's velocity must be a finite BodyVelocity")
        if int(self.hold_max_frames) < 1:
            raise ValueError(f"hold_max_frames must be >= 1, got {self.hold_max_frames}")

    @property
    def n_actions(self) -> int:
        return len(self.velocities)

    def velocity(self, action: int) -> BodyVelocity:
        if not 0 <= int(action) < len(self.velocities):
            raise ValueError(f"action {action} not in range({len(self.velocities)})")
        return self.velocities[int(action)]

    def scaled(self, max_speed: float | None = None, max_omega: float | None = None) -> ActionMap:
        """The same actions with ``vx`` and ``vy`` scaled so that the largest of them is
        ``max_speed`` in magnitude, and ``omega`` so that the largest is ``max_omega`` (None, or no
        action that moves that way: unchanged). Each part is ``v / largest * max``, so the
        velocities ``sign * speed`` of a ternary map become ``sign * max`` exactly."""
        top_v = max(max(abs(v.vx), abs(v.vy)) for v in self.velocities)
        top_w = max(abs(v.omega) for v in self.velocities)
        sv = None if max_speed is None or top_v == 0.0 else (top_v, float(max_speed))
        sw = None if max_omega is None or top_w == 0.0 else (top_w, float(max_omega))
        if sv is None and sw is None:
            return self

        def part(value: float, scale: tuple[float, float] | None) -> float:
            return value if scale is None else value / scale[0] * scale[1]

        velocities = tuple(BodyVelocity(part(v.vx, sv), part(v.vy, sv), part(v.omega, sw)) for v in self.velocities)
        return dataclasses.replace(self, velocities=velocities)


@runtime_checkable
class Drivable(Protocol):
    """An environment whose actions are a robot's body velocities, so that a run trained in it can
    drive a robot (``modlearn deploy``): :meth:`action_map` says how."""

    def action_map(self) -> ActionMap: ...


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
    then both read, the caller's ``velocity`` (the agent's action, see :class:`ActionMap`)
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
