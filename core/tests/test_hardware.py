"""SafeDrive, DriveLimits and the velocity limits of modlearn.hardware, on an in-memory drive."""

from __future__ import annotations

import math

import pytest
from modlearn import ComponentConfig
from modlearn.hardware import (
    BodyVelocity,
    DriveLimits,
    Health,
    LifecycleError,
    SafeDrive,
    clamp_body,
    limit_velocity,
    slew,
)


class FakeConfig(ComponentConfig):
    limits: DriveLimits = DriveLimits(max_speed=1.0, max_omega=2.0, max_accel=2.0, max_angular_accel=4.0)
    watchdog_s: float = 0.1


class FakeDrive(SafeDrive):
    """Records what it would send."""

    kind = "fake"
    Config = FakeConfig

    def __init__(self, config: FakeConfig | None = None) -> None:
        super().__init__(config)
        self.sent: list[tuple[float, float, float]] = []
        self.kicked = 0
        self.estops_sent = 0

    def on_activate(self) -> None:
        self._rearm()

    def read(self, now: float | None = None) -> None:
        pass

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        now = 0.0 if now is None else now
        stopped = self._stopped
        self._vel = vel = self._limited_velocity(now, stopped)
        self.sent.append(vel)
        if self._kick_due(now, stopped, 0.5):
            self.kicked += 1
        self._mark_written()
        self._last_write = now

    def _zero_now(self) -> None:
        self._vel = (0.0, 0.0, 0.0)
        self.sent.append(self._vel)

    def _estop_now(self) -> None:
        self.estops_sent += 1


@pytest.fixture
def drive():
    d = FakeDrive()
    d.configure()
    d.activate()
    d._last_write = 0.0
    yield d
    d.close()


def test_clamp_slew_and_limit_velocity():
    assert clamp_body(3.0, 4.0, -9.0, 1.0, 2.0) == pytest.approx((0.6, 0.8, -2.0))
    assert slew((0, 0, 0), (1.0, 0.0, 1.0), 0.1, 0.2) == pytest.approx((0.1, 0.0, 0.2))
    assert slew((0, 0, 0), (0.05, 0.0, -0.1), 0.1, 0.2) == (0.05, 0.0, -0.1)
    lim = DriveLimits(max_speed=1.0, max_omega=2.0, max_accel=2.0, max_angular_accel=4.0)
    assert limit_velocity((0, 0, 0), BodyVelocity(5.0, 0.0, 5.0), lim, 0.1) == pytest.approx((0.2, 0.0, 0.4))
    assert limit_velocity((0.9, 0, 1.9), BodyVelocity(5.0, 0.0, 5.0), lim, 1.0) == pytest.approx((1.0, 0.0, 2.0))


def test_drive_limits_defaults_and_strictness():
    assert DriveLimits().model_dump() == dict(max_speed=1.2, max_omega=3.0, max_accel=3.0, max_angular_accel=12.0)
    with pytest.raises(ValueError):
        DriveLimits(max_speed=0.0)
    with pytest.raises(ValueError):
        DriveLimits(max_sped=1.0)


def test_command_rejects_non_finite_and_keeps_the_target(drive):
    drive.command(BodyVelocity(0.5, 0.0, 0.0))
    with pytest.raises(ValueError):
        drive.command(BodyVelocity(math.nan, 0.0, 0.0))
    with pytest.raises(ValueError):
        drive.command((1.0, 0.0, 0.0))  # type: ignore[arg-type]
    assert drive._target == BodyVelocity(0.5, 0.0, 0.0)
    assert drive.status().counters["rejected_commands"] == 2


def test_write_slews_towards_the_clamped_target(drive):
    drive.command(BodyVelocity(5.0, 0.0, 0.0))
    for i in range(1, 11):
        drive.write(i * 0.05)
    assert drive.sent[0] == pytest.approx((0.1, 0.0, 0.0))
    assert drive.sent[-1] == pytest.approx((1.0, 0.0, 0.0))
    drive.write(10.0)  # a long gap counts as at most watchdog_s
    assert drive.sent[-1] == pytest.approx((1.0, 0.0, 0.0))


def test_kicks_are_rate_limited_and_dropped_when_stopped(drive):
    drive.command(BodyVelocity(), kick=True)
    drive.write(1.0)
    drive.command(BodyVelocity(), kick=True)
    drive.write(1.2)  # within 0.5 s: dropped
    drive.command(BodyVelocity(), kick=True)
    drive.write(1.6)
    assert drive.kicked == 2


def test_estop_is_latched_until_cleared_while_inactive(drive):
    drive.command(BodyVelocity(0.5, 0.0, 0.0), kick=True)
    drive.estop("test")
    st = drive.status()
    assert st.estop and st.counters["estops"] == 1 and "e-stop: test" in st.errors
    assert st.health is Health.OK and drive.estops_sent == 1
    drive.command(BodyVelocity(0.5, 0.0, 0.0), kick=True)
    drive.write(1.0)
    assert drive.sent[-1] == (0.0, 0.0, 0.0) and drive.kicked == 0
    with pytest.raises(LifecycleError):
        drive.clear_estop()
    drive.deactivate()
    with pytest.raises(LifecycleError):
        drive.activate()
    drive.clear_estop()
    drive.activate()
    assert not drive.status().estop and drive.status().errors == ()


def test_dead_is_latched_until_reactivated(drive):
    drive.command(BodyVelocity(0.5, 0.0, 0.0))
    assert drive._latch_dead("lost it") is True
    assert drive._latch_dead("lost it again") is False
    st = drive.status()
    assert st.health is Health.DEAD and st.counters["dead"] == 1
    assert st.errors == ("lost it", "lost it again")
    drive.command(BodyVelocity(0.5, 0.0, 0.0))
    assert drive._target == BodyVelocity()
    drive.deactivate()
    drive.activate()
    assert drive.status().health is Health.OK


def test_errors_degrade_for_a_while(drive):
    drive._error("bus hiccup")
    assert drive.health is Health.DEGRADED
    drive._degraded_until = 0.0
    assert drive.health is Health.OK and drive.status().errors == ("bus hiccup",)


def test_watchdog_trips_once_per_stall(drive):
    assert not drive._write_overdue(0.05)
    assert drive._write_overdue(0.2) and drive._write_overdue(0.3)
    st = drive.status()
    assert st.counters["watchdog_trips"] == 1 and drive.stall_error in st.errors
    drive.write(0.35)
    assert not drive._write_overdue(0.4)
    assert drive._write_overdue(0.5)
    assert drive.status().counters["watchdog_trips"] == 2
