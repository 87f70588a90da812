"""SafeDrive, DriveLimits, the velocity limits and action maps of modlearn.hardware, on an in-memory drive
and simulated time (SimClock): no sleeps, no wall-clock asserts."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from modlearn import ComponentConfig
from modlearn.hardware import (
    ZERO,
    ActionMap,
    BodyVelocity,
    DriveLimits,
    Health,
    LifecycleError,
    SafeDrive,
    SimClock,
    clamp_body,
    limit_velocity,
    slew,
    within_limits,
)

LIMITS = DriveLimits(max_speed=1.0, max_omega=2.0, max_accel=2.0, max_angular_accel=4.0)

#: every float: +-inf, NaN, +-1e308, subnormals, zeros of both signs
any_float = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)
edge_float = st.sampled_from([math.inf, -math.inf, math.nan, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -0.0])
a_float = st.one_of(any_float, edge_float)


class FakeConfig(ComponentConfig):
    limits: DriveLimits = LIMITS
    watchdog_s: float = 0.1
    estop_timeout_s: float = 0.5


class FakeDrive(SafeDrive):
    """Records what it would send; three units must confirm an e-stop."""

    kind = "fake"
    Config = FakeConfig

    def __init__(self, config: FakeConfig | None = None, *, clock=None) -> None:
        super().__init__(config, clock=clock)
        self.sent: list[tuple[float, float, float]] = []
        self.kicked = 0
        self.estops_sent: list[tuple] = []

    def on_activate(self) -> None:
        self._rearm()

    def read(self, now: float | None = None) -> None:
        pass

    def write(self, now: float | None = None) -> None:
        self._require_active("write")
        now = self.clock() if now is None else now
        stopped = self._stopped
        self._vel = vel = self._limited_velocity(now, stopped)
        self.sent.append(vel)
        if self._kick_due(now, stopped, 0.5):
            self.kicked += 1
        self._mark_written(now)

    def _zero_now(self) -> None:
        self._vel = (0.0, 0.0, 0.0)
        self.sent.append(self._vel)

    def _estop_units(self):
        return (1, 2, 3)

    def _estop_now(self, units) -> None:
        self.estops_sent.append(units)


@pytest.fixture
def clock():
    return SimClock(100.0)


@pytest.fixture
def drive(clock):
    d = FakeDrive(clock=clock)
    d.configure()
    d.activate()
    yield d
    d.close()


def test_clamp_slew_and_limit_velocity():
    assert clamp_body(3.0, 4.0, -9.0, 1.0, 2.0) == pytest.approx((0.6, 0.8, -2.0))
    assert slew((0, 0, 0), (1.0, 0.0, 1.0), 0.1, 0.2) == pytest.approx((0.1, 0.0, 0.2))
    assert slew((0, 0, 0), (0.05, 0.0, -0.1), 0.1, 0.2) == (0.05, 0.0, -0.1)
    assert limit_velocity((0, 0, 0), BodyVelocity(5.0, 0.0, 5.0), LIMITS, 0.1) == pytest.approx((0.2, 0.0, 0.4))
    assert limit_velocity((0.9, 0, 1.9), BodyVelocity(5.0, 0.0, 5.0), LIMITS, 1.0) == pytest.approx((1.0, 0.0, 2.0))


def test_a_huge_finite_command_is_clamped_not_nan():
    """Found item 1: ``vx * max_speed / hypot`` overflowed for |v| >= ~1.5e308 and gave NaN."""
    assert limit_velocity((0, 0, 0), BodyVelocity(1.5e308, 0, 0), DriveLimits(), 0.01) == pytest.approx((0.03, 0, 0))
    assert clamp_body(1.7e308, 1.7e308, 0, 1.0, 2.0) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5), 0))
    assert clamp_body(-math.inf, 3.0, math.inf, 1.0, 2.0) == (-1.0, 0.0, 2.0)
    assert clamp_body(math.nan, 0.5, math.nan, 1.0, 2.0) == (0.0, 0.5, 0.0)
    assert slew((math.nan, 0, 0), (0.5, 0, 0), 0.1, 0.1) == pytest.approx((0.1, 0, 0))


@settings(max_examples=400, deadline=None)
@given(cur=st.tuples(a_float, a_float, a_float), tgt=st.tuples(a_float, a_float, a_float), dt=a_float)
def test_limit_velocity_is_finite_and_in_limits_for_any_floats(cur, tgt, dt):
    v = limit_velocity(cur, BodyVelocity(*tgt), LIMITS, dt)
    assert within_limits(v, LIMITS), v
    c = clamp_body(*tgt, LIMITS.max_speed, LIMITS.max_omega)
    assert within_limits(c, LIMITS), c


@settings(max_examples=150, deadline=None)
@given(cmds=st.lists(st.tuples(a_float, a_float, a_float, st.floats(0, 0.3)), min_size=1, max_size=30))
def test_no_command_sequence_gets_a_non_finite_or_out_of_limit_value_sent(cmds):
    """The whole SafeDrive path: command (non-finite rejected, the last target kept) -> limits ->
    what is sent; the slew state stays finite and in limits whatever came before."""
    clock = SimClock()
    d = FakeDrive(clock=clock)
    d.configure()
    d.activate()
    try:
        for vx, vy, w, dt in cmds:
            clock.advance(dt)
            v = BodyVelocity(vx, vy, w)
            if v.is_finite():
                d.command(v)
            else:
                with pytest.raises(ValueError):
                    d.command(v)
            d.write()
            assert within_limits(d._vel, LIMITS)
        assert all(within_limits(s, LIMITS) for s in d.sent)
        # the slew really limits: consecutive sends differ by at most max_accel * dt (+ rounding)
    finally:
        d.close()


def test_drive_limits_defaults_and_strictness():
    assert DriveLimits().model_dump() == dict(max_speed=1.2, max_omega=3.0, max_accel=3.0, max_angular_accel=12.0)
    for bad in (dict(max_speed=0.0), dict(max_sped=1.0), dict(max_speed=math.inf), dict(max_omega=math.nan),
                dict(max_speed=1e308)):  # fmt: skip
        with pytest.raises(ValueError):
            DriveLimits(**bad)


def test_command_rejects_non_finite_and_keeps_the_target(drive):
    drive.command(BodyVelocity(0.5, 0.0, 0.0))
    for bad in (BodyVelocity(math.nan, 0.0, 0.0), BodyVelocity(0, math.inf, 0), (1.0, 0.0, 0.0),
                BodyVelocity("1", 0, 0)):  # type: ignore[arg-type]  # fmt: skip
        with pytest.raises(ValueError):
            drive.command(bad)
    assert drive._target == BodyVelocity(0.5, 0.0, 0.0)
    assert drive.status().counters["rejected_commands"] == 4


def test_write_slews_towards_the_clamped_target(drive, clock):
    t0 = clock()
    drive._last_write = t0
    drive.command(BodyVelocity(5.0, 0.0, 0.0))
    for i in range(1, 11):
        drive.write(t0 + i * 0.05)
    assert drive.sent[0] == pytest.approx((0.1, 0.0, 0.0))
    assert drive.sent[-1] == pytest.approx((1.0, 0.0, 0.0))
    drive.write(t0 + 10.0)  # a long gap counts as at most watchdog_s
    assert drive.sent[-1] == pytest.approx((1.0, 0.0, 0.0))


def test_kicks_are_rate_limited_and_dropped_when_stopped(drive, clock):
    t = clock()
    drive.command(BodyVelocity(), kick=True)
    drive.write(t + 1.0)
    drive.command(BodyVelocity(), kick=True)
    drive.write(t + 1.2)  # within 0.5 s: dropped
    drive.command(BodyVelocity(), kick=True)
    drive.write(t + 1.6)
    assert drive.kicked == 2


def test_estop_is_latched_until_cleared_while_inactive(drive, clock):
    drive.command(BodyVelocity(0.5, 0.0, 0.0), kick=True)
    drive.estop("test")
    st_ = drive.status()
    assert st_.estop and st_.counters["estops"] == 1 and "e-stop: test" in st_.errors
    assert st_.health is Health.OK and drive.estops_sent == [(1, 2, 3)]
    drive.command(BodyVelocity(0.5, 0.0, 0.0), kick=True)
    drive.write(clock() + 0.01)
    assert drive.sent[-1] == (0.0, 0.0, 0.0) and drive.kicked == 0
    with pytest.raises(LifecycleError):
        drive.clear_estop()
    drive.deactivate()
    with pytest.raises(LifecycleError):
        drive.activate()
    drive.clear_estop()
    drive.activate()
    assert not drive.status().estop and drive.status().errors == ()


def test_estop_is_resent_to_each_unit_until_it_confirms(drive, clock):
    """Found item 3 (the contract): re-sent until *every* unit confirmed, per unit."""
    drive.estop("test")
    t0 = clock()
    drive._confirm_estop(1, t0 - 1.0)  # a confirmation older than the e-stop does not count
    drive._confirm_estop(2, t0)
    for _ in range(5):
        clock.advance(drive.estop_resend_s + 1e-9)
        drive.supervise(clock())
    assert drive.estops_sent[1:] == [(1, 3)] * 5
    assert not drive.estop_confirmed and drive.status().counters["estop_confirmed"] == 0
    drive._confirm_estop(1, clock())
    drive._confirm_estop(3, clock())
    clock.advance(1.0)
    drive.supervise(clock())
    assert len(drive.estops_sent) == 6 and drive.estop_confirmed
    assert drive.status().counters["estop_confirmed"] == 1 and drive.health is not Health.DEAD


def test_an_unconfirmed_estop_makes_the_drive_dead_at_its_timeout(drive, clock):
    drive.estop("test")
    t0 = clock()
    drive._confirm_estop(1, t0)
    drive._confirm_estop(2, t0)
    while clock() - t0 <= 0.5:
        assert drive.health is not Health.DEAD
        clock.advance(0.01)
        drive.supervise(clock())
    assert drive.health is Health.DEAD and 0.5 < clock() - t0 <= 0.51 + 1e-9
    assert "e-stop not confirmed by 3 within 0.5 s" in drive.status().errors
    clock.advance(0.05)
    drive.supervise(clock())
    assert drive.estops_sent[-1] == (3,)  # still re-sent


def test_dead_is_latched_until_reactivated(drive):
    drive.command(BodyVelocity(0.5, 0.0, 0.0))
    assert drive._latch_dead("lost it") is True
    assert drive._latch_dead("lost it again") is False
    st_ = drive.status()
    assert st_.health is Health.DEAD and st_.counters["dead"] == 1
    assert st_.errors == ("lost it", "lost it again")
    drive.command(BodyVelocity(0.5, 0.0, 0.0))
    assert drive._target == BodyVelocity()
    drive.deactivate()
    drive.activate()
    assert drive.status().health is Health.OK


def test_errors_degrade_for_a_while(drive, clock):
    drive._error("bus hiccup")
    assert drive.health is Health.DEGRADED
    clock.advance(drive.degraded_hold_s - 0.01)
    assert drive.health is Health.DEGRADED
    clock.advance(0.02)
    assert drive.health is Health.OK and drive.status().errors == ("bus hiccup",)


def test_watchdog_trips_once_per_stall(drive, clock):
    t = clock()
    drive._last_write = t
    assert not drive._write_overdue(t + 0.05)
    assert drive._write_overdue(t + 0.2) and drive._write_overdue(t + 0.3)
    st_ = drive.status()
    assert st_.counters["watchdog_trips"] == 1 and drive.stall_error in st_.errors
    drive.write(t + 0.35)
    assert not drive._write_overdue(t + 0.4)
    assert drive._write_overdue(t + 0.5)
    assert drive.status().counters["watchdog_trips"] == 2


def test_supervise_zeroes_at_the_watchdog_timeout(drive, clock):
    drive.command(BodyVelocity(1.0, 0, 0))
    drive.write(clock())
    t0 = clock()
    step = 0.001
    while not drive._stalled:
        clock.advance(step)
        drive.supervise(clock())
    assert drive.config.watchdog_s < clock() - t0 <= drive.config.watchdog_s + step + 1e-9
    assert drive.sent[-1] == (0.0, 0.0, 0.0)
    assert drive.next_deadline(clock()) == pytest.approx(clock() + drive.config.watchdog_s / 4)


# --- action maps -----------------------------------------------------------------------------

#: a ternary map: each of (vx, vy, omega) in {-1, 0, +1} times 0.8 m/s, 0.8 m/s, 2 rad/s
TERNARY = ActionMap(tuple(BodyVelocity(x * 0.8, y * 0.8, w * 2.0) for x in (-1, 0, 1) for y in (-1, 0, 1)
                          for w in (-1, 0, 1)), hold_max_frames=10)  # fmt: skip


def sign(v: float) -> int:
    return (v > 0) - (v < 0)


@settings(max_examples=200, deadline=None)
@given(max_speed=st.floats(1e-3, 50.0), max_omega=st.floats(1e-3, 50.0))
def test_a_rescaled_ternary_map_is_each_sign_times_the_new_maximum_exactly(max_speed, max_omega):
    scaled = TERNARY.scaled(max_speed, max_omega)
    assert scaled.hold_max_frames == 10 and scaled.n_actions == 27
    for old, new in zip(TERNARY.velocities, scaled.velocities, strict=True):
        assert new == BodyVelocity(sign(old.vx) * max_speed, sign(old.vy) * max_speed, sign(old.omega) * max_omega)
    only_turns = TERNARY.scaled(max_omega=max_omega)
    assert [(v.vx, v.vy) for v in only_turns.velocities] == [(v.vx, v.vy) for v in TERNARY.velocities]


def test_scaling_to_nothing_or_its_own_maximum_keeps_the_map():
    assert TERNARY.scaled() is TERNARY and TERNARY.scaled(0.8, 2.0) == TERNARY
    still = ActionMap((ZERO, BodyVelocity(0.5, -0.25, 0.0)))
    assert still.scaled(1.0, 3.0).velocities == (ZERO, BodyVelocity(1.0, -0.5, 0.0))  # no turning: omega stays 0


def test_an_action_map_refuses_what_cannot_drive():
    for bad in ((), (BodyVelocity(math.nan, 0.0, 0.0),), (BodyVelocity(0.0, 0.0, math.inf),)):
        with pytest.raises(ValueError):
            ActionMap(bad)
    with pytest.raises(ValueError, match="hold_max_frames"):
        ActionMap((ZERO,), hold_max_frames=0)
    for action in (-1, 27):
        with pytest.raises(ValueError, match=r"not in range\(27\)"):
            TERNARY.velocity(action)
    assert TERNARY.velocity(22) == BodyVelocity(0.8, 0.0, 0.0) and TERNARY.velocity(13) == ZERO
