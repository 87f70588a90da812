"""Omni-wheel kinematics for 3 or 4 wheels (numpy).

Wheel i at angle theta_i and distance L from the centre, rolling tangentially, radius r:
its surface speed is ``-sin(theta_i) vx + cos(theta_i) vy + L omega``, so the wheel speed is
``w = J v`` with ``J[i] = [-sin theta_i, cos theta_i, L] / r``. The motor turns
``gear_ratio * w`` (negated where ``invert``). The forward kinematics is the least-squares
``v = pinv(J) w`` (exact for 3 wheels; for 4 wheels it averages out wheel slip).
"""

from __future__ import annotations

import numpy as np
from modlearn.hardware import clamp_body, slew

from modlearn_hw_can.config import KinematicsConfig

__all__ = ["OmniKinematics", "desaturate", "clamp_body", "slew"]


class OmniKinematics:
    def __init__(self, cfg: KinematicsConfig) -> None:
        th = np.radians(np.asarray(cfg.wheel_angles_deg, float))
        self.n_wheels = len(th)
        self.jacobian = np.stack([-np.sin(th), np.cos(th), np.full_like(th, cfg.wheel_distance)], axis=1)
        self.jacobian /= cfg.wheel_radius
        if np.linalg.matrix_rank(self.jacobian) < 3:
            raise ValueError("wheel layout cannot make every body motion (the wheel angles are degenerate)")
        self.pinv = np.linalg.pinv(self.jacobian)
        inv = cfg.invert or (False,) * self.n_wheels
        self.motor_sign = np.where(np.asarray(inv, bool), -1.0, 1.0) * cfg.gear_ratio

    def wheel_speeds(self, vx: float, vy: float, omega: float) -> np.ndarray:
        """Wheel angular speeds [rad/s at the wheel] of a body velocity (inverse kinematics)."""
        return self.jacobian @ np.array([vx, vy, omega], float)

    def body_velocity(self, wheel_speeds: np.ndarray) -> tuple[float, float, float]:
        """Body velocity of measured wheel speeds (forward kinematics, least squares)."""
        v = self.pinv @ np.asarray(wheel_speeds, float)
        return float(v[0]), float(v[1]), float(v[2])

    def to_motor(self, wheel_speeds: np.ndarray) -> np.ndarray:
        return np.asarray(wheel_speeds, float) * self.motor_sign

    def from_motor(self, motor_speeds: np.ndarray) -> np.ndarray:
        return np.asarray(motor_speeds, float) / self.motor_sign


def desaturate(speeds: np.ndarray, limit: float) -> tuple[np.ndarray, float]:
    """Scale all ``speeds`` by one factor so that none exceeds ``limit``; the body velocity they
    make keeps its direction (and the ratio of turning to driving). Returns (speeds, factor)."""
    peak = float(np.max(np.abs(speeds))) if len(speeds) else 0.0
    if peak <= limit:
        return speeds, 1.0
    k = limit / peak
    return speeds * k, k
