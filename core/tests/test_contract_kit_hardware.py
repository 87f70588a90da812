"""The contract kit's robot checks (check_drive, check_perception): a good drive and perception
pass; drives and perceptions that break one promise each fail with that promise named. All on
simulated time (SimClock)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import pytest
from modlearn import ComponentConfig
from modlearn.hardware import ZERO, BodyVelocity, DriveLimits, Observation, Perception, SafeDrive
from modlearn.testing import ADVERSARIAL_FLOATS, adversarial_velocities, check_drive, check_perception


class IdealConfig(ComponentConfig):
    limits: DriveLimits = DriveLimits(max_speed=1.0, max_omega=2.0)
    watchdog_s: float = 0.1


class IdealDrive(SafeDrive):
    """A base that moves exactly as last sent; ``wire`` records every velocity sent."""

    kind: ClassVar[str] = "ideal"
    Config = IdealConfig

    def __init__(self, config: IdealConfig | None = None, **context: Any) -> None:
        super().__init__(config, **context)
        self.wire: list[tuple[float, float, float]] = []

    def on_activate(self) -> None:
        self._rearm()

    def on_deactivate(self) -> None:
        self.stop()

    def read(self, now: float | None = None) -> None:
        self._measured = BodyVelocity(*self._vel)

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        now = self.clock() if now is None else now
        stopped = self._stopped
        self._send(self._limited_velocity(now, stopped))
        if self._kick_due(now, stopped, 0.5):
            self._kicks += 1
        self._mark_written(now)

    def _send(self, v: tuple[float, float, float]) -> None:
        self._vel = v
        self.wire.append(v)

    def _zero_now(self) -> None:
        self._send((0.0, 0.0, 0.0))

    def _estop_now(self, units: tuple[Any, ...]) -> None:
        self._zero_now()
        for unit in units:
            self._confirm_estop(unit, self.clock())


def ideal(cls: type[IdealDrive] = IdealDrive):
    return lambda clock: cls(IdealConfig(), clock=clock)


def test_a_good_drive_passes():
    check_drive(ideal())


def test_a_good_drive_passes_when_the_wire_is_observed():
    drives: list[IdealDrive] = []

    def make(clock):
        drives.append(IdealDrive(IdealConfig(), clock=clock))
        return drives[-1]

    check_drive(make, sent=lambda: drives[-1].wire[-1] if drives[-1].wire else None)
    assert drives[0].wire and all(math.isfinite(x) for v in drives[0].wire for x in v)


def test_adversarial_velocities_hold_every_edge_value_in_every_component():
    vs = adversarial_velocities()
    for component in ("vx", "vy", "omega"):
        seen = [getattr(v, component) for v in vs]
        for edge in ADVERSARIAL_FLOATS:
            assert any(x == edge or (math.isnan(x) and math.isnan(edge)) for x in seen), (component, edge)
    assert any(v.is_finite() for v in vs) and any(not v.is_finite() for v in vs)


class ForwardsNaN(IdealDrive):
    """Takes any command and sends it unlimited."""

    def command(self, velocity: BodyVelocity, *, kick: bool = False) -> None:
        self._target = velocity

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        self._send((0.0, 0.0, 0.0) if self._stopped else self._target.as_tuple())
        self._mark_written(now)


class RefusesLate(IdealDrive):
    """Raises ValueError for NaN, but only after taking it as the target (SafeDrive's limits then
    send 0 for it: the previous target is lost)."""

    def command(self, velocity: BodyVelocity, *, kick: bool = False) -> None:
        self._target = velocity
        super().command(velocity, kick=kick)


class SendsRefused(RefusesLate):
    """Raises ValueError for NaN after taking it as the target, and sends the target unlimited."""

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        self._send((0.0, 0.0, 0.0) if self._stopped else self._target.as_tuple())
        self._mark_written(now)


class Unlimited(IdealDrive):
    """Rejects non-finite commands but sends finite ones without the limits."""

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        self._send((0.0, 0.0, 0.0) if self._stopped else self._target.as_tuple())
        self._mark_written(now)


class IgnoresLifecycle(IdealDrive):
    """Writes in any state."""

    def write(self, now: float | None = None) -> None:
        now = self.clock() if now is None else now
        self._send(self._limited_velocity(now, self._stopped))
        self._mark_written(now)


class SkipsTransitionChecks(IdealDrive):
    """Activates from any state."""

    def activate(self) -> None:
        self.on_activate()
        self.lifecycle = type(self.lifecycle).ACTIVE


class NoWatchdog(IdealDrive):
    """Its supervise() never stops a stalled loop."""

    def supervise(self, now: float) -> None:
        self._supervise_estop(now)


class LazyStop(IdealDrive):
    """stop() only clears the target: the zero goes out with the next write."""

    def stop(self) -> None:
        self._target = ZERO


class ForgetfulEstop(IdealDrive):
    """estop() stops the wheels but does not latch."""

    def estop(self, reason: str = "estop") -> None:
        self._target = ZERO
        self._zero_now()


class StaleTarget(IdealDrive):
    """Keeps the target commanded while inactive."""

    def on_activate(self) -> None:
        target = self._target
        self._rearm()
        self._target = target


class ClearsWhileActive(IdealDrive):
    def clear_estop(self) -> None:
        with self._lock:
            self._estop = False


@pytest.mark.parametrize(
    "cls, message",
    [
        (ForwardsNaN, r"ForwardsNaN: command\(BodyVelocity\(vx=nan.* must raise ValueError"),
        (RefusesLate, r"RefusesLate: a refused command must leave the previous target in place"),
        (SendsRefused, r"SendsRefused: a non-finite velocity \(nan, 0.0, 0.0\) reached the device"),
        (Unlimited, r"Unlimited: the velocity .* reached the device, outside config.limits"),
        (IgnoresLifecycle, r"IgnoresLifecycle: write\(\) before configure\(\) must raise LifecycleError"),
        (SkipsTransitionChecks, r"SkipsTransitionChecks: activate\(\) in state unconfigured must raise LifecycleError"),
        (NoWatchdog, r"NoWatchdog: the watchdog must stop the drive when no write\(\) came for watchdog_s \(0.1 s\)"),
        (LazyStop, r"LazyStop: stop\(\) must send zero velocity at once"),
        (ForgetfulEstop, r"ForgetfulEstop: status\(\).estop must be True after estop\(\)"),
        (StaleTarget, r"StaleTarget: a target commanded before activate\(\) must not move the drive after it"),
        (ClearsWhileActive, r"ClearsWhileActive: clear_estop\(\) while ACTIVE must raise LifecycleError"),
    ],
)
def test_a_drive_that_breaks_a_promise_fails_naming_it(cls, message):
    with pytest.raises(AssertionError, match=message):
        check_drive(ideal(cls))


def test_a_drive_that_does_not_show_its_motion_is_told_to_pass_sent():
    class Numb(IdealDrive):
        def read(self, now=None):
            pass

    with pytest.raises(AssertionError, match="Numb: the drive must move on command.*pass sent="):
        check_drive(ideal(Numb))


def test_a_drive_without_a_watchdog_timeout_fails():
    class NoTimeoutConfig(ComponentConfig):
        limits: DriveLimits = DriveLimits()

    with pytest.raises(AssertionError, match="config.watchdog_s must be a positive number"):
        check_drive(lambda clock: IdealDrive(NoTimeoutConfig(), clock=clock))


# --- perception ------------------------------------------------------------------------------


class CountConfig(ComponentConfig):
    n_states: int = 7
    episode: int = 5


class Counting(Perception):
    """State k mod n_states at frame k; an episode is ``episode`` frames."""

    kind: ClassVar[str] = "counting"
    Config = CountConfig

    def __init__(self, config: CountConfig | None = None, **context: Any) -> None:
        super().__init__(config, **context)
        self.n_states = self.config.n_states
        self.frame = 0
        self.obs: Observation | None = None

    def _make(self, now: float) -> Observation:
        return Observation(state=self.frame % self.n_states, raw={"frame": self.frame},
                           done=self.frame >= self.config.episode, stamp=now)  # fmt: skip

    def reset(self, *, seed=None, options=None) -> Observation:
        self.frame = 0
        self.obs = self._make(0.0 if self.obs is None else self.obs.stamp)
        return self.obs

    def read(self, now: float | None = None) -> None:
        self._require_active("read")
        self.frame += 1
        self.obs = self._make(float(now or 0.0))

    def observe(self) -> Observation:
        return self.obs


def test_a_good_perception_passes():
    check_perception(lambda: Counting(), n_states=7)


class OutOfRange(Counting):
    def _make(self, now: float) -> Observation:
        return Observation(state=self.frame, stamp=now)


class FreshEachObserve(Counting):
    """observe() makes a new observation instead of returning the last read's."""

    def observe(self) -> Observation:
        self.frame += 1
        return self._make(self.obs.stamp)


class BackInTime(Counting):
    def _make(self, now: float) -> Observation:
        return Observation(state=0, stamp=-now)


class NotAnObservation(Counting):
    def observe(self) -> Observation:
        return {"state": 0}  # type: ignore[return-value]


class ActivatesTwice(Counting):
    def activate(self) -> None:
        self.lifecycle = type(self.lifecycle).ACTIVE


@pytest.mark.parametrize(
    "cls, message",
    [
        (OutOfRange, r"OutOfRange: observe\(\): state 7 is not an int in range\(n_states\) = range\(7\)"),
        (FreshEachObserve, r"FreshEachObserve: observe\(\) must return the observation of the last read\(\)"),
        (BackInTime, r"BackInTime: observation stamps must not go back"),
        (NotAnObservation, r"NotAnObservation: observe\(\) must return an Observation, got dict"),
        (ActivatesTwice, r"ActivatesTwice: activate\(\) in state unconfigured must raise LifecycleError"),
    ],
)
def test_a_perception_that_breaks_a_promise_fails_naming_it(cls, message):
    with pytest.raises(AssertionError, match=message):
        check_perception(lambda: cls(CountConfig(episode=10)))


def test_a_perception_of_another_state_count_fails():
    with pytest.raises(AssertionError, match="Counting: n_states is 7, configured 9"):
        check_perception(lambda: Counting(), n_states=9)
