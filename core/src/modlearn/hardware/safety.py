"""The safety every drive shares: the command limits (:class:`DriveLimits`, :func:`clamp_body`,
:func:`slew`, :func:`limit_velocity`: finite and in limits for any float input), simulated time for
tests (:class:`SimClock`) and :class:`SafeDrive`, the drive base class with the transport-independent
safety behaviour on an injected clock. See :mod:`modlearn.hardware`."""

from __future__ import annotations

import math
import threading
import time
from abc import abstractmethod
from collections import Counter
from collections.abc import Callable
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from modlearn.hardware.contracts import (
    ZERO,
    BodyVelocity,
    Drive,
    DriveStatus,
    Health,
    LifecycleError,
    LifecycleState,
    Odometry,
)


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
