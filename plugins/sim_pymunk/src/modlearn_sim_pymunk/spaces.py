"""The paper's state and action spaces (section 4, Fig. 4) and the omni-directional mirror model.

State components, in index order (``state_shape``):

* ``col`` (11): column of the ball's image centroid; 0 is the robot's far left, 10 its far right.
* ``row`` (11): row of the ball's image centroid; 0 is far ahead, 10 far behind.
* ``opp`` (8), ``left`` (8), ``right`` (8): the angle, seen from the passer, from the ball to the
  opponent / left teammate / right teammate, in 45-degree bins. Bin 0 is centred on 0 (in line
  with the ball), bins increase counter-clockwise (bin 2 = 90 degrees to the left of the ball).

``index = (((col * 11 + row) * 8 + opp) * 8 + left) * 8 + right``, in ``range(61952)``.

The mirror maps ground distance ``d`` (from the robot's centre) to the normalised image radius
``r = d / (d + d0)`` (1 is the mirror's rim): monotone, saturating, fine near the robot and coarse
far away, like a real omni camera. Azimuth is preserved (the mirror is rotationally symmetric),
so ahead is up in the image and the robot's left is image left. The 11 x 11 grid covers
``[-1, 1]^2``; cell (5, 5) is the robot itself and the kick region lies in cell (5, 4).

Action ``a`` in ``range(27)``: ``a = 9 * ix + 3 * iy + iw`` with each ``i`` in {0, 1, 2} meaning
{-1, 0, +1} times the max speed: ``x_d`` forward, ``y_d`` to the robot's left, ``w_d``
counter-clockwise. Action 13 is (0, 0, 0), action 22 is full speed straight ahead.
"""

from __future__ import annotations

import math
from typing import NamedTuple

STATE_SHAPE: tuple[int, int, int, int, int] = (11, 11, 8, 8, 8)
N_STATES = 11 * 11 * 8 * 8 * 8
N_ACTIONS = 27
GRID = 11
ANGLE_BINS = 8
_BIN = 2 * math.pi / ANGLE_BINS
_TWO_PI = 2 * math.pi


class StateComponents(NamedTuple):
    """One discrete state split into its parts (see the module docstring)."""

    col: int
    row: int
    opp: int
    left: int
    right: int


def encode_state(components: tuple[int, int, int, int, int]) -> int:
    """State index of ``(col, row, opp, left, right)``."""
    col, row, opp, left, right = components
    for value, size, name in zip(components, STATE_SHAPE, StateComponents._fields, strict=True):
        if not 0 <= value < size:
            raise ValueError(f"state component {name}={value} not in range({size})")
    return (((col * GRID + row) * ANGLE_BINS + opp) * ANGLE_BINS + left) * ANGLE_BINS + right


def decode_state(index: int) -> StateComponents:
    """``(col, row, opp, left, right)`` of a state index."""
    if not 0 <= index < N_STATES:
        raise ValueError(f"state index {index} not in range({N_STATES})")
    index, right = divmod(int(index), ANGLE_BINS)
    index, left = divmod(index, ANGLE_BINS)
    index, opp = divmod(index, ANGLE_BINS)
    col, row = divmod(index, GRID)
    return StateComponents(col, row, opp, left, right)


def decode_action(action: int) -> tuple[int, int, int]:
    """``(x_d, y_d, w_d)`` signs, each in {-1, 0, 1}, of an action index."""
    if not 0 <= action < N_ACTIONS:
        raise ValueError(f"action {action} not in range({N_ACTIONS})")
    ix, rest = divmod(int(action), 9)
    iy, iw = divmod(rest, 3)
    return ix - 1, iy - 1, iw - 1


def action_velocity(action: int, max_speed: float, max_omega: float) -> tuple[float, float, float]:
    """``(x_d, y_d, w_d)`` of an action index at these speeds: its signs times ``max_speed``
    [m/s] (``x_d``, ``y_d``) and ``max_omega`` [rad/s] (``w_d``)."""
    sx, sy, sw = decode_action(action)
    return sx * max_speed, sy * max_speed, sw * max_omega


def encode_action(x_d: int, y_d: int, w_d: int) -> int:
    """Action index of the signs ``(x_d, y_d, w_d)``, each in {-1, 0, 1}."""
    return 9 * (x_d + 1) + 3 * (y_d + 1) + (w_d + 1)


def mirror_radius(distance: float, d0: float) -> float:
    """Normalised image radius of a ground point ``distance`` metres from the robot."""
    return distance / (distance + d0)


def image_point(forward: float, left: float, d0: float) -> tuple[float, float]:
    """Image coordinates ``(u, v)`` in [-1, 1] of a ground point given in the robot frame:
    ``u`` to the image right (robot's right), ``v`` up (robot's forward)."""
    d = math.hypot(forward, left)
    if d == 0.0:
        return 0.0, 0.0
    k = 1.0 / (d + d0)  # r / d
    return -left * k, forward * k


def image_cell(u: float, v: float) -> tuple[int, int]:
    """``(col, row)`` of the 11 x 11 grid cell holding image point ``(u, v)``."""
    col = int((u + 1.0) * (GRID / 2))
    row = int((1.0 - v) * (GRID / 2))
    return min(max(col, 0), GRID - 1), min(max(row, 0), GRID - 1)


def angle_bin(angle: float) -> int:
    """8-bin index of an angle (radians); bin 0 is centred on 0, counter-clockwise increasing."""
    return int(((angle + _BIN / 2) % _TWO_PI) // _BIN) % ANGLE_BINS
