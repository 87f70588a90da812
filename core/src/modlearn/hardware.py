"""Hardware contracts: a robot's drive and perception, and the environment they make.

Two slots connect a trained learner to a robot (or to a hardware-in-the-loop stand):

* :class:`Drive` (slot ``drive``) -- takes body velocities ``(vx, vy, omega)`` in the robot frame
  (x ahead, y to the left, omega counter-clockwise; m/s, m/s, rad/s) and kick commands, reports
  its :class:`DriveStatus` (health, latched e-stop, errors, wheel speeds, odometry).
* :class:`Perception` (slot ``perception``) -- yields an :class:`Observation`: the discrete state
  index the learner's policy is built on, plus the raw measurements it came from.

Both follow ros2_control's hardware-component lifecycle::

    UNCONFIGURED --configure--> INACTIVE --activate--> ACTIVE
                  <--cleanup--           <--deactivate--

and, while ACTIVE, one control cycle is ``read`` (take in what the device reported) ->
``update`` (the controller decides; here :class:`RobotEnvironment` and the agent) -> ``write``
(send the commands). Transitions that are not on this graph raise :class:`LifecycleError`.
Subclasses implement the ``on_*`` callbacks; the public methods keep the state.

Hardware-in-the-loop: a perception source that is a simulator also implements
:class:`Actuated`. Each cycle :class:`RobotEnvironment` hands it the body velocity the drive
*measured* (forward kinematics of the wheel feedback) and the kicks the drive executed, so the
simulated robot moves as the (emulated) motors turn. Neither component knows the other; the core
composes them. A drive may also offer :meth:`Drive.make_emulator` (a device emulator for dry runs,
started by ``modlearn deploy --emulate``).

:class:`SafeDrive` is a :class:`Drive` base class with the transport-independent safety
behaviour (command validation, latched e-stop and DEAD, counters and error log, health, speed
clamp and acceleration slew limits from :class:`DriveLimits`, host watchdog timing, the e-stop
repeated until every unit confirms it); a plugin's drive adds only its transport. Its clock is a
constructor argument (:class:`SimClock` in tests), so all of its timing runs on simulated time
in tests.

Whatever the input, a value that leaves :func:`limit_velocity` is finite and inside the limits
(any float, including +-inf, NaN, +-1e308 and subnormals; the arithmetic cannot overflow), and
no state of the limits can hold a non-finite value.
"""

from __future__ import annotations

import enum
import math
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field

from modlearn.interfaces import Component

__all__ = [
    "Health",
    "LifecycleState",
    "LifecycleError",
    "HardwareError",
    "BodyVelocity",
    "Odometry",
    "DriveStatus",
    "Observation",
    "HardwareComponent",
    "Drive",
    "DriveLimits",
    "SafeDrive",
    "SimClock",
    "within_limits",
    "clamp_body",
    "slew",
    "limit_velocity",
    "Perception",
    "Actuated",
    "Emulator",
    "TernaryActions",
    "RobotEnvironment",
]


class Health(enum.IntEnum):
    """How well a device works. ``DEAD`` is latched: only ``deactivate`` + ``activate`` re-arms."""

    OK = 0
    DEGRADED = 1  #: working, with problems (bus errors, a stalled loop that recovered, dropped frames)
    DEAD = 2  #: stopped for safety (lost heartbeat, bus gone after retries, device fault)


class LifecycleState(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"


class LifecycleError(RuntimeError):
    """A lifecycle transition or cycle call that the current state does not allow."""


class HardwareError(RuntimeError):
    """The device failed a transition (no heartbeat at activation, bus cannot be opened)."""


@dataclass(frozen=True)
class BodyVelocity:
    """A body velocity in the robot frame: ``vx`` ahead, ``vy`` left [m/s], ``omega`` CCW [rad/s]."""

    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.vx, self.vy, self.omega))

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.vx, self.vy, self.omega)


ZERO = BodyVelocity()


@dataclass(frozen=True)
class Odometry:
    """Pose integrated from the wheel feedback (odometry frame = pose at activation) and the
    measured body velocity (robot frame)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    velocity: BodyVelocity = ZERO


@dataclass(frozen=True)
class DriveStatus:
    """What a drive reports after :meth:`Drive.read`.

    ``wheel_speeds`` are measured and ``wheel_commands`` commanded wheel speeds [rad/s at the
    wheel]; ``errors`` are human-readable and stay until cleared; ``counters`` count events
    (frames ignored by reason, retries, watchdog trips, ...); ``kicks`` counts kicks the device
    confirmed.
    """

    health: Health
    estop: bool
    errors: tuple[str, ...] = ()
    wheel_speeds: tuple[float, ...] = ()
    wheel_commands: tuple[float, ...] = ()
    odometry: Odometry = field(default_factory=Odometry)
    kicks: int = 0
    counters: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Observation:
    """What a perception source yields each cycle.

    ``state`` is the discrete state index (in ``range(Perception.n_states)``) the learner acts on;
    ``raw`` holds the measurements it was built from (component specific: image centroids,
    angles, the true state in a simulator, ...). ``kick_ready`` says the ball lies where the
    kicker reaches it (the paper's automatic "pinball" kicker). ``done`` ends an episode (a
    simulator's trial outcome); ``info`` has extra, e.g. ``"outcome"``. ``stamp`` is the
    ``time.perf_counter()`` at which the observation was made.
    """

    state: int
    raw: Mapping[str, Any] = field(default_factory=dict)
    kick_ready: bool = False
    done: bool = False
    info: Mapping[str, Any] = field(default_factory=dict)
    stamp: float = field(default_factory=time.perf_counter)


class HardwareComponent(Component, ABC):
    """A component with the ros2_control lifecycle and a read/write cycle.

    Context keywords at construction: none. Subclasses override the ``on_*`` callbacks; the base
    class checks the transitions. ``close()`` brings any state back to UNCONFIGURED (safe to call
    twice, and from ``finally`` blocks).
    """

    def __init__(self, config: Any = None, **context: Any) -> None:
        super().__init__(config, **context)
        self.lifecycle = LifecycleState.UNCONFIGURED

    # --- transitions -------------------------------------------------------------------------

    def _transition(self, expected: LifecycleState, target: LifecycleState, name: str) -> None:
        if self.lifecycle is not expected:
            raise LifecycleError(f"{type(self).__name__}.{name}() in state {self.lifecycle.value}; "
                                 f"needs {expected.value}")  # fmt: skip
        getattr(self, f"on_{name}")()
        self.lifecycle = target

    def configure(self) -> None:
        """Acquire resources (open the bus, build the world); UNCONFIGURED -> INACTIVE."""
        self._transition(LifecycleState.UNCONFIGURED, LifecycleState.INACTIVE, "configure")

    def activate(self) -> None:
        """Arm: start sending commands / producing observations; INACTIVE -> ACTIVE."""
        self._transition(LifecycleState.INACTIVE, LifecycleState.ACTIVE, "activate")

    def deactivate(self) -> None:
        """Disarm (a drive stops its wheels first); ACTIVE -> INACTIVE."""
        self._transition(LifecycleState.ACTIVE, LifecycleState.INACTIVE, "deactivate")

    def cleanup(self) -> None:
        """Release resources (threads joined, bus closed); INACTIVE -> UNCONFIGURED."""
        self._transition(LifecycleState.INACTIVE, LifecycleState.UNCONFIGURED, "cleanup")

    def close(self) -> None:
        """Deactivate and clean up from whatever state; never raises a lifecycle error."""
        if self.lifecycle is LifecycleState.ACTIVE:
            self.deactivate()
        if self.lifecycle is LifecycleState.INACTIVE:
            self.cleanup()

    def _require_active(self, what: str) -> None:
        if self.lifecycle is not LifecycleState.ACTIVE:
            raise LifecycleError(f"{type(self).__name__}.{what}() needs state active, not {self.lifecycle.value}")

    def on_configure(self) -> None:
        pass

    def on_activate(self) -> None:
        pass

    def on_deactivate(self) -> None:
        pass

    def on_cleanup(self) -> None:
        pass

    # --- the cycle ---------------------------------------------------------------------------

    @abstractmethod
    def read(self, now: float | None = None) -> None:
        """Take in what the device reported since the last cycle (``now``: ``perf_counter()``)."""

    def write(self, now: float | None = None) -> None:
        """Send this cycle's commands."""


class Drive(HardwareComponent):
    """An omni-directional base with a kicker.

    :meth:`command` sets the target of the next :meth:`write`; a non-finite value raises
    ``ValueError`` and leaves the previous target in place (then zero, if the caller keeps
    failing: the host watchdog). :meth:`estop` is latched in the drive and in the device and is
    sent at once, from any thread; it is cleared only by :meth:`clear_estop` while INACTIVE.
    """

    slot: ClassVar[str] = "drive"

    @abstractmethod
    def command(self, velocity: BodyVelocity, *, kick: bool = False) -> None:
        """Target body velocity for the next write; ``kick`` fires the kicker once."""

    @abstractmethod
    def stop(self) -> None:
        """Zero velocity, sent now (not at the next write)."""

    @abstractmethod
    def estop(self, reason: str = "estop") -> None:
        """Latched emergency stop, sent now and repeated until the device confirms it."""

    @abstractmethod
    def clear_estop(self) -> None:
        """Release a latched e-stop (only while INACTIVE)."""

    @abstractmethod
    def status(self) -> DriveStatus:
        """Health, e-stop, errors, wheel speeds, odometry, counters (as of the last read)."""

    def make_emulator(self) -> Emulator:
        """A device emulator matching this drive's configuration, for dry runs and tests."""
        raise NotImplementedError(f"{type(self).__name__} has no emulator")


Vector3 = tuple[float, float, float]


class DriveLimits(BaseModel):
    """Command limits of a drive: the speed clamp and the acceleration slew limits that
    :meth:`SafeDrive.write` applies before the command reaches the device. Finite and bounded,
    so that the limit arithmetic cannot overflow."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_speed: float = Field(1.2, gt=0, le=1e3, allow_inf_nan=False, description="|(vx, vy)| clamp [m/s]")
    max_omega: float = Field(3.0, gt=0, le=1e4, allow_inf_nan=False, description="|omega| clamp [rad/s]")
    max_accel: float = Field(3.0, gt=0, le=1e5, allow_inf_nan=False, description="slew limit on (vx, vy) [m/s^2]")
    max_angular_accel: float = Field(12.0, gt=0, le=1e6, allow_inf_nan=False,
                                     description="slew limit on omega [rad/s^2]")  # fmt: skip


def _real(v: float) -> float:
    """``v`` as a float, NaN as 0.0 (a NaN says nothing about where to go)."""
    v = float(v)
    return 0.0 if math.isnan(v) else v


def clamp_body(vx: float, vy: float, omega: float, max_speed: float, max_omega: float) -> Vector3:
    """Clamp the translation's magnitude (keeping its direction) and the rotation.

    Finite and inside the limits for any float input: a NaN component counts as 0, an infinite
    translation points along its infinite components, and the magnitude is taken after scaling
    by the larger component, so ``hypot`` cannot overflow (``vx * max_speed / hypot(vx, vy)``
    does for |v| >= ~1.3e308)."""
    vx, vy, omega = _real(vx), _real(vy), _real(omega)
    if math.isinf(vx) or math.isinf(vy):
        vx, vy = (math.copysign(1.0, v) if math.isinf(v) else 0.0 for v in (vx, vy))
    m = max(abs(vx), abs(vy))
    if m > max_speed:
        ux, uy = vx / m, vy / m  # components in [-1, 1]
        k = max_speed / math.hypot(ux, uy)
        vx, vy = ux * k, uy * k
    else:
        s = math.hypot(vx, vy)  # <= sqrt(2) * max_speed: no overflow
        if s > max_speed:
            vx, vy = vx * (max_speed / s), vy * (max_speed / s)
    return vx, vy, min(max(omega, -max_omega), max_omega)


def slew(current: Vector3, target: Vector3, dv: float, dw: float) -> Vector3:
    """Move ``current`` toward ``target`` by at most ``dv`` (translation, as a vector) and ``dw``.

    ``current`` and ``target`` must be finite (a non-finite ``current`` restarts from zero); a
    non-finite or negative step counts as no step."""
    if not all(math.isfinite(v) for v in current):
        current = (0.0, 0.0, 0.0)
    dv = dv if math.isfinite(dv) and dv > 0 else 0.0
    dw = dw if math.isfinite(dw) and dw > 0 else 0.0
    ex, ey = target[0] - current[0], target[1] - current[1]
    e = math.hypot(ex, ey)
    if e <= dv:
        vx, vy = target[0], target[1]
    else:
        vx, vy = current[0] + ex * (dv / e), current[1] + ey * (dv / e)
    ew = target[2] - current[2]
    w = target[2] if abs(ew) <= dw else current[2] + math.copysign(dw, ew)
    return vx, vy, w


def limit_velocity(current: Vector3, target: BodyVelocity, limits: DriveLimits, dt: float) -> Vector3:
    """The velocity to send after ``dt`` seconds at ``current``: ``target`` clamped to the speed
    limits, approached no faster than the acceleration limits. Finite and inside the limits for
    any input (see :func:`clamp_body`)."""
    t = clamp_body(*target.as_tuple(), limits.max_speed, limits.max_omega)
    dt = dt if math.isfinite(dt) and dt > 0 else 0.0
    v = slew(current, t, limits.max_accel * dt, limits.max_angular_accel * dt)
    return clamp_body(*v, limits.max_speed, limits.max_omega)


def within_limits(v: Vector3, limits: DriveLimits, rel: float = 1e-9) -> bool:
    """``v`` is finite and inside ``limits`` (up to rounding, ``rel``)."""
    return (all(math.isfinite(c) for c in v) and math.hypot(v[0], v[1]) <= limits.max_speed * (1 + rel)
            and abs(v[2]) <= limits.max_omega * (1 + rel))  # fmt: skip


class SimClock:
    """Simulated time for tests of timing behaviour: ``clock()`` reads it, :meth:`advance` and
    :meth:`sleep` move it. A :class:`SafeDrive` given one also waits on it (``sleep``)."""

    def __init__(self, start: float = 0.0) -> None:
        self.t = float(start)

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        self.t += max(float(dt), 0.0)
        return self.t

    def sleep(self, dt: float) -> None:
        self.advance(dt)


class SafeDrive(Drive):
    """A :class:`Drive` with the safety behaviour every transport shares.

    It keeps the target (:meth:`command` rejects non-finite values, zeroes the target while
    e-stopped or DEAD and queues a kick), the latched e-stop (cleared only by :meth:`clear_estop`
    while INACTIVE; re-sent by :meth:`supervise` every ``estop_resend_s`` to each unit of
    :meth:`_estop_units` that has not confirmed it, and DEAD when one has not within
    ``estop_timeout_s``), the latched DEAD state (re-armed only by ``deactivate`` + ``activate``:
    :meth:`_rearm`), event counters and the error log, :attr:`health` (DEGRADED for
    ``degraded_hold_s`` after an error), the velocity to send each cycle
    (:meth:`_limited_velocity`, :func:`limit_velocity`) and the host watchdog's timing
    (:meth:`_write_overdue`). The config must have ``limits`` (a :class:`DriveLimits`) and
    ``watchdog_s`` [s]; ``estop_timeout_s`` [s] is optional (default 0.5).

    Time: every reading of the time is ``self.clock()`` (constructor keyword ``clock``, default
    ``time.perf_counter``); waits use ``self.sleep`` (the clock's ``sleep`` if it has one, as
    :class:`SimClock`, else ``time.sleep``). :meth:`supervise` holds the periodic checks; the
    transport runs it from its own thread (where the watchdog runs), at least every
    ``watchdog_s / 4``, so a stop comes at its timeout whatever the control loop does.

    A subclass implements the transport: ``_zero_now`` (zero velocity to the device at once,
    from any thread), ``_estop_now`` (the e-stop to the given units), ``read``, ``write`` (using
    :meth:`_limited_velocity`, :meth:`_kick_due` and :meth:`_mark_written`), the device checks
    of :meth:`supervise` and the lifecycle callbacks (``on_activate`` starts with
    :meth:`_rearm`). Counters and errors may be recorded from any thread; ``_lock``
    (re-entrant) guards them.
    """

    degraded_hold_s: ClassVar[float] = 2.0  #: health stays DEGRADED this long after a transient problem
    estop_resend_s: ClassVar[float] = 0.05  #: an unconfirmed e-stop is re-sent this often
    stall_error: ClassVar[str] = "control loop stalled: zero velocity sent"  #: the watchdog's error

    def __init__(self, config: Any = None, *, clock: Callable[[], float] | None = None, **context: Any) -> None:
        super().__init__(config, **context)
        self.clock: Callable[[], float] = clock if clock is not None else time.perf_counter
        self.sleep: Callable[[float], None] = getattr(clock, "sleep", time.sleep)
        self._lock = threading.RLock()
        self.counters: Counter[str] = Counter()
        self._errors: dict[str, None] = {}
        self._estop = False
        self._estop_unconfirmed: set[Any] = set()
        self._estop_since = 0.0
        self._estop_last_tx = 0.0
        self._dead = False
        self._degraded_until = -math.inf
        SafeDrive._reset_motion(self)

    def _reset_motion(self) -> None:
        """Forget the commanded and measured motion (construction, activation); extended by
        subclasses."""
        self._target = ZERO
        self._vel: Vector3 = (0.0, 0.0, 0.0)  # sent last, after the limits
        self._measured = ZERO
        self._pose: Any = (0.0, 0.0, 0.0)
        self._last_write = self.clock()
        self._stalled = False
        self._kick_pending = False
        self._last_kick = -math.inf
        self._kicks = 0

    # --- bookkeeping -------------------------------------------------------------------------

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counters[key] += n

    def _degrade(self) -> None:
        """Health DEGRADED for the next ``degraded_hold_s``."""
        with self._lock:
            self._degraded_until = self.clock() + self.degraded_hold_s

    def _error(self, text: str, *, degrade: bool = True) -> None:
        """Log an error (kept until the next activation), DEGRADED unless ``degrade`` is false."""
        with self._lock:
            self._errors[text] = None
            if degrade:
                self._degrade()

    def _latch_dead(self, reason: str) -> bool:
        """Latch DEAD, drop the target and a pending kick, log ``reason``; the first time also
        count ``dead``, zero the wheels and return True (the caller then makes the device safe)."""
        with self._lock:
            first = not self._dead
            self._dead = True
            self._target = ZERO
            self._kick_pending = False
            self._error(reason)
            if first:
                self._count("dead")
        if first:
            self._zero_now()
        return first

    def _rearm(self) -> None:
        """Start of ``on_activate``: refuse while e-stopped; clear DEAD, health, errors, motion."""
        if self._estop:
            raise LifecycleError("e-stop is latched: clear_estop() before activate()")
        with self._lock:
            self._dead = False
            self._degraded_until = -math.inf
            self._errors.clear()
            self._reset_motion()

    @property
    def health(self) -> Health:
        if self._dead:
            return Health.DEAD
        if self.clock() < self._degraded_until:
            return Health.DEGRADED
        return Health.OK

    @property
    def _stopped(self) -> bool:
        return self._estop or self._dead

    # --- the cycle ---------------------------------------------------------------------------

    def command(self, velocity: BodyVelocity, *, kick: bool = False) -> None:
        try:
            finite = isinstance(velocity, BodyVelocity) and velocity.is_finite()
        except TypeError:  # a component that is not a number
            finite = False
        if not finite:
            self._count("rejected_commands")
            raise ValueError(f"non-finite velocity command {velocity!r}")
        if self._stopped:
            self._target = ZERO
            return
        self._target = velocity
        if kick:
            self._kick_pending = True

    def _limited_velocity(self, now: float, stopped: bool) -> Vector3:
        """This cycle's velocity: zero if ``stopped``, else the target under the config's
        ``limits`` over the time since the last write (at most ``watchdog_s``); finite and inside
        the limits whatever the target (:func:`limit_velocity`)."""
        if stopped:
            return (0.0, 0.0, 0.0)
        dt = now - self._last_write
        dt = min(max(dt, 0.0), self.config.watchdog_s) if math.isfinite(dt) else 0.0
        return limit_velocity(self._vel, self._target, self.config.limits, dt)

    def _kick_due(self, now: float, stopped: bool, min_interval: float) -> bool:
        """Take the pending kick: True if it fires now (not ``stopped``, ``min_interval`` [s]
        since the last one)."""
        due = self._kick_pending and not stopped and now - self._last_kick >= min_interval
        if due:
            self._last_kick = now
        self._kick_pending = False
        return due

    def _mark_written(self, now: float | None = None) -> None:
        """End of ``write``: the watchdog's clock restarts (at ``now``, default the clock)."""
        self._stalled = False
        self._last_write = self.clock() if now is None else now

    def _write_overdue(self, now: float) -> bool:
        """True while no write came for ``watchdog_s``; the first time per stall :meth:`_on_stall`."""
        if now - self._last_write <= self.config.watchdog_s:
            return False
        if not self._stalled:
            self._stalled = True
            self._on_stall()
        return True

    def _on_stall(self) -> None:
        """A stall began: count ``watchdog_trips`` and log :attr:`stall_error`."""
        self._count("watchdog_trips")
        self._error(self.stall_error)

    def supervise(self, now: float) -> None:
        """The periodic safety checks (the transport's thread; tests on simulated time): the
        e-stop re-sent until confirmed (:meth:`_supervise_estop`), the device's own checks
        (:meth:`_supervise_device`, e.g. heartbeat timeouts) and, while ACTIVE, the host
        watchdog (zero velocity while no write came for ``watchdog_s``)."""
        self._supervise_estop(now)
        if self.lifecycle is not LifecycleState.ACTIVE:
            return
        self._supervise_device(now)
        if self._write_overdue(now):
            self._zero_now()

    def _supervise_device(self, now: float) -> None:
        """The transport's periodic device checks (default: none)."""

    def next_deadline(self, now: float) -> float:
        """When :meth:`supervise` must run next at the latest for its stops to come on time
        (the watchdog's and e-stop re-send's deadlines; transports add theirs)."""
        t = self._last_write + self.config.watchdog_s if not self._stalled else now + self.config.watchdog_s / 4
        if self._estop and self._estop_unconfirmed:
            t = min(t, self._estop_last_tx + self.estop_resend_s, self._estop_since + self._estop_timeout_s)
        return t

    @abstractmethod
    def _zero_now(self) -> None:
        """Send zero velocity now (any thread) and set the last sent velocity to zero."""

    # --- commands from any thread ------------------------------------------------------------

    def stop(self) -> None:
        self._target = ZERO
        self._kick_pending = False
        self._zero_now()

    @property
    def _estop_timeout_s(self) -> float:
        return float(getattr(self.config, "estop_timeout_s", 0.5))

    def _estop_units(self) -> tuple[Any, ...]:
        """The units that must each confirm an e-stop (motor controller nodes, a vehicle);
        default: one."""
        return (0,)

    def estop(self, reason: str = "estop") -> None:
        now = self.clock()
        with self._lock:
            first = not self._estop
            self._estop = True
            self._target = ZERO
            self._kick_pending = False
            if first or not self._estop_unconfirmed:
                self._estop_unconfirmed = set(self._estop_units())
                self._estop_since = now
            self._estop_last_tx = now
        self._error(f"e-stop: {reason}", degrade=False)
        self._count("estops")
        self._estop_now(tuple(sorted(self._estop_unconfirmed)))

    def _confirm_estop(self, unit: Any, stamp: float) -> None:
        """``unit`` showed it is stopped at ``stamp`` (counts only for an e-stop sent before)."""
        with self._lock:
            if self._estop and unit in self._estop_unconfirmed and stamp >= self._estop_since:
                self._estop_unconfirmed.discard(unit)

    @property
    def estop_confirmed(self) -> bool:
        """A latched e-stop that every unit confirmed."""
        return self._estop and not self._estop_unconfirmed

    def _supervise_estop(self, now: float) -> None:
        """Re-send an unconfirmed e-stop to the units that have not confirmed it; DEAD when one
        has not within ``estop_timeout_s`` while ACTIVE (the re-sending goes on)."""
        with self._lock:
            if not (self._estop and self._estop_unconfirmed):
                return
            late = now - self._estop_since > self._estop_timeout_s
            resend = now - self._estop_last_tx >= self.estop_resend_s
            units = tuple(sorted(self._estop_unconfirmed))
            if resend:
                self._estop_last_tx = now
        if late and not self._dead and self.lifecycle is LifecycleState.ACTIVE:
            self._count("estop_timeouts")
            self._latch_dead(f"e-stop not confirmed by {', '.join(map(str, units))} within {self._estop_timeout_s} s")
        if resend:
            self._count("estop_resends")
            self._estop_now(units)

    @abstractmethod
    def _estop_now(self, units: tuple[Any, ...]) -> None:
        """Send the e-stop to ``units`` (of :meth:`_estop_units`) now; no link: nothing."""

    def clear_estop(self) -> None:
        if self.lifecycle is LifecycleState.ACTIVE:
            raise LifecycleError("clear_estop() only while inactive (deactivate first)")
        self._clear_device_estop()
        with self._lock:
            self._estop = False
            self._estop_unconfirmed = set()

    def _clear_device_estop(self) -> None:
        """Release the device's e-stop, before the drive's latch is cleared (default: nothing)."""

    def status(self) -> DriveStatus:
        with self._lock:
            errors = tuple(self._errors)
            counters = dict(self.counters)
            counters["estop_confirmed"] = int(self.estop_confirmed)
            self._add_counters(counters)
            kicks = self._kicks
        speeds, commands = self._wheel_status()
        x, y, th = self._pose
        return DriveStatus(
            health=self.health,
            estop=self._estop,
            errors=errors,
            wheel_speeds=speeds,
            wheel_commands=commands,
            odometry=Odometry(x, y, th, self._measured),
            kicks=kicks,
            counters=counters,
        )

    def _add_counters(self, counters: dict[str, int]) -> None:
        """Add transport counters to a :meth:`status` (called holding ``_lock``)."""

    def _wheel_status(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Measured and commanded wheel speeds for :meth:`status` (default: none)."""
        return (), ()


class Perception(HardwareComponent):
    """A source of observations at the camera rate.

    ``n_states`` is the size of the state space its ``Observation.state`` lives in (checked
    against the trained agent's). :meth:`reset` starts an episode (a simulator starts a trial;
    a camera just returns the current view).
    """

    slot: ClassVar[str] = "perception"
    n_states: int

    @abstractmethod
    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None) -> Observation:
        """Start an episode; return the first observation."""

    @abstractmethod
    def observe(self) -> Observation:
        """The observation of the last :meth:`read`."""


@runtime_checkable
class Actuated(Protocol):
    """A perception source that simulates the robot it observes (hardware-in-the-loop).

    ``actuate`` is called once per cycle, before ``read``, with the body velocity the drive
    measured, the number of kicks it executed since the previous call and the cycle period
    ``dt`` [s]; the simulator advances by one camera frame with that motion.
    """

    def actuate(self, velocity: BodyVelocity, kicks: int, dt: float) -> None: ...


class Emulator(Protocol):
    """A device emulator running beside the host (its own thread or process)."""

    def start(self) -> None: ...

    def stop(self) -> None: ...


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
    """One control cycle of :class:`RobotEnvironment`."""

    observation: Observation
    velocity: BodyVelocity
    kick: bool
    status: DriveStatus
    frame_sent: float  #: perf_counter() when the drive's write returned


class RobotEnvironment:
    """A :class:`Drive` and a :class:`Perception` as one robot the trained agent acts on.

    :meth:`cycle` is one read -> update -> write: if the perception is :class:`Actuated`
    (hardware-in-the-loop) it first gets the drive's measured velocity and executed kicks;
    then both read, the caller's ``velocity`` (the agent's action, see :class:`TernaryActions`)
    goes to the drive, with a kick when the observation says the ball is kickable
    (``auto_kick``), and the drive writes. A drive that is DEAD or e-stopped gets zero velocity.
    """

    def __init__(self, drive: Drive, perception: Perception, *, auto_kick: bool = True) -> None:
        self.drive, self.perception, self.auto_kick = drive, perception, auto_kick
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
        now = time.perf_counter() if now is None else now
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
        return CycleResult(observation, velocity, kick, self.drive.status(), time.perf_counter())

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
