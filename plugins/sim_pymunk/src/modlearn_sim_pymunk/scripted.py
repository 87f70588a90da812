"""A scripted passer for checks and demos: it reads the true world (not the discrete state),
lines up behind the ball towards a chosen teammate and drives through it, using only the 27
discrete actions."""

from __future__ import annotations

import math

import numpy as np

from modlearn_sim_pymunk.env import PassingEnv
from modlearn_sim_pymunk.outcomes import PassOutcome
from modlearn_sim_pymunk.spaces import encode_action


def _sign(value: float, deadband: float) -> int:
    return 0 if abs(value) <= deadband else (1 if value > 0 else -1)


class ScriptedPasser:
    """Passes to ``side`` ("left" or "right"); with probability ``epsilon`` a random action."""

    def __init__(self, side: str, epsilon: float = 0.0, seed: int = 0, standoff: float = 0.2) -> None:
        if side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', not {side!r}")
        self.side, self.epsilon, self.standoff = side, epsilon, standoff
        self.rng = np.random.default_rng(seed)

    def act(self, env: PassingEnv) -> int:
        if self.epsilon and self.rng.random() < self.epsilon:
            return int(self.rng.integers(0, 27))
        cfg, view = env.config, env.view
        assert view is not None
        mx, my = cfg.teammate_left if self.side == "left" else cfg.teammate_right
        bx, by = view.ball
        px, py, th = view.passer
        d = math.hypot(mx - bx, my - by)
        ux, uy = (mx - bx) / d, (my - by) / d
        aim = math.atan2(uy, ux)
        heading_err = (aim - th + math.pi) % (2 * math.pi) - math.pi
        back = cfg.contact_distance + self.standoff
        gx, gy = bx - back * ux, by - back * uy  # the lining-up point behind the ball
        ex, ey = gx - px, gy - py
        c, s = math.cos(th), math.sin(th)
        lined_up = math.hypot(ex, ey) < 0.08 and abs(heading_err) < 0.08
        if lined_up or getattr(self, "_charging", False):
            self._charging = math.hypot(bx - px, by - py) < back + 0.1
            bl = -s * (bx - px) + c * (by - py)  # ball's lateral offset in the passer frame
            return encode_action(1, _sign(bl, 0.02), _sign(heading_err, 0.03))
        fx, ly = c * ex + s * ey, -s * ex + c * ey
        dist = math.hypot(fx, ly)
        return encode_action(
            _sign(fx, max(0.03, 0.35 * dist)), _sign(ly, max(0.03, 0.35 * dist)), _sign(heading_err, 0.04)
        )

    def reset(self) -> None:
        self._charging = False


def run_trials(env: PassingEnv, passer: ScriptedPasser, policy: str, n: int, seed: int = 0,
               transitions: list | None = None) -> list[PassOutcome]:  # fmt: skip
    """How each of ``n`` trials of ``passer`` against ``policy`` ended (:class:`PassOutcome`);
    appends ``(s, a, s2)`` to ``transitions`` when given."""
    outcomes = []
    for k in range(n):
        s, info = env.reset(seed=seed + k, options={"opponent_policy": policy})
        passer.reset()
        while True:
            a = passer.act(env)
            s2, _, term, trunc, info = env.step(a)
            if transitions is not None:
                transitions.append((s, a, s2))
            s = s2
            if term or trunc:
                break
        outcomes.append(env.outcome)
    return outcomes
