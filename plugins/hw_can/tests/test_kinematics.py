"""Omni-wheel IK/FK round trips for 3 and 4 wheels; desaturation keeps the direction."""

from __future__ import annotations

import numpy as np
import pytest
from modlearn_hw_can.config import KinematicsConfig
from modlearn_hw_can.kinematics import OmniKinematics, clamp_body, desaturate, slew

LAYOUTS = {
    "3 wheels": KinematicsConfig(wheel_angles_deg=(60, 180, 300), wheel_distance=0.17, wheel_radius=0.03),
    "4 wheels": KinematicsConfig(wheel_angles_deg=(45, 135, 225, 315), wheel_distance=0.15, wheel_radius=0.025,
                                 gear_ratio=3.5, invert=(False, True, False, True)),  # fmt: skip
    "4 uneven": KinematicsConfig(wheel_angles_deg=(30, 150, 225, 315), wheel_distance=0.16, wheel_radius=0.03),
}


@pytest.mark.parametrize("name", LAYOUTS)
def test_ik_fk_round_trip(name):
    kin = OmniKinematics(LAYOUTS[name])
    rng = np.random.default_rng(0)
    for v in rng.uniform(-2, 2, size=(200, 3)):
        motor = kin.to_motor(kin.wheel_speeds(*v))
        back = kin.body_velocity(kin.from_motor(motor))
        np.testing.assert_allclose(back, v, atol=1e-9)


def test_known_wheel_speeds_three_wheels():
    kin = OmniKinematics(LAYOUTS["3 wheels"])
    # pure rotation: every wheel rolls at L * omega / r
    np.testing.assert_allclose(kin.wheel_speeds(0, 0, 1.0), [0.17 / 0.03] * 3)
    # straight ahead: the wheel at 180 deg does not turn, the others turn opposite ways
    w = kin.wheel_speeds(1.0, 0, 0)
    assert abs(w[1]) < 1e-12 and w[0] == pytest.approx(-w[2])


def test_inversion_and_gear():
    cfg = LAYOUTS["4 wheels"]
    kin = OmniKinematics(cfg)
    w = kin.wheel_speeds(0.3, 0.1, 0.5)
    np.testing.assert_allclose(kin.to_motor(w), w * 3.5 * np.array([1, -1, 1, -1]))


@pytest.mark.parametrize("name", LAYOUTS)
def test_desaturation_keeps_direction(name):
    kin = OmniKinematics(LAYOUTS[name])
    v = np.array([3.0, -2.0, 6.0])
    motor = kin.to_motor(kin.wheel_speeds(*v))
    limited, k = desaturate(motor, 20.0)
    assert k < 1 and np.max(np.abs(limited)) == pytest.approx(20.0)
    back = np.array(kin.body_velocity(kin.from_motor(limited)))
    np.testing.assert_allclose(back, v * k, atol=1e-9)  # same direction, scaled
    assert np.dot(back, v) / (np.linalg.norm(back) * np.linalg.norm(v)) == pytest.approx(1.0)


def test_no_desaturation_below_limit():
    s = np.array([1.0, -2.0, 3.0])
    out, k = desaturate(s, 3.0)
    assert k == 1.0 and out is s


def test_clamp_and_slew():
    assert clamp_body(3.0, 4.0, 9.0, 1.0, 2.0) == pytest.approx((0.6, 0.8, 2.0))
    assert slew((0, 0, 0), (1.0, 0.0, 1.0), 0.1, 0.2) == pytest.approx((0.1, 0.0, 0.2))
    assert slew((0, 0, 0), (0.05, 0.0, -0.1), 0.1, 0.2) == (0.05, 0.0, -0.1)


def test_layout_validation():
    with pytest.raises(ValueError, match="3 or 4"):
        KinematicsConfig(wheel_angles_deg=(0, 120))
    with pytest.raises(ValueError, match="invert"):
        KinematicsConfig(invert=(True,))
    with pytest.raises(ValueError, match="degenerate"):
        OmniKinematics(KinematicsConfig(wheel_angles_deg=(0, 0, 180)))
