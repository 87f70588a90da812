"""The 3-on-1 passing task as a :class:`modlearn.Environment` and a :class:`gymnasium.Env`.

One trial: the passer (the learner) drives to the ball; the automatic kicker kicks the ball along
the passer's heading as soon as it lies in the kick region; the trial ends when the ball reaches
a teammate's reception zone (success), touches the opponent (intercepted), hits a wall after a
kick or leaves the field (out of bounds), stops after a kick (stopped), or after ``max_frames``
camera frames (timeout, a truncation).

Reward of a ``step``: ``reward_success`` (+1) when it ends in a success, ``reward_failure`` (0)
when it ends in any other terminal outcome, nothing extra on timeout, minus ``step_cost`` (0.002) per
camera frame the step covered.

The pymunk module is imported when the first environment is built, not when this module is.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from math import atan2, cos, hypot, sin
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces as gym_spaces
from modlearn import Environment
from modlearn.hardware import ActionMap, BodyVelocity

from modlearn_sim_pymunk.config import PassingConfig
from modlearn_sim_pymunk.opponents import BUILTIN_POLICIES, OpponentPolicy, WorldView
from modlearn_sim_pymunk.outcomes import PassOutcome
from modlearn_sim_pymunk.spaces import (
    N_ACTIONS,
    N_STATES,
    STATE_SHAPE,
    StateComponents,
    action_velocity,
    decode_action,
    decode_state,
    encode_state,
)

if TYPE_CHECKING:
    from modlearn_sim_pymunk.physics import World

_BIN = 2 * math.pi / 8
_RUNNING = PassOutcome.NONE
_INFO_OUTCOME = {o: (o.outcome, o.value) for o in PassOutcome}  # info's "outcome" and "outcome_detail"
_INFO_RUNNING = _INFO_OUTCOME[_RUNNING]  # most steps' (an identity test is cheaper than an Enum's hash)


def registered_policies() -> dict[str, Callable[[], OpponentPolicy]]:
    """Opponent-policy factories by name: the built-in names first (as the modlearn registry
    holds them, slot ``opponent_policy``, else the built-in class), then the registry's others."""
    found: dict[str, Callable[[], OpponentPolicy]] = {}
    try:
        from modlearn import get_registry

        registry = get_registry()
        for name in registry.kinds("opponent_policy"):
            found[name] = registry.get("opponent_policy", name)
    except Exception:  # no usable registry: the built-ins still work
        pass
    out: dict[str, Callable[[], OpponentPolicy]] = {n: found.pop(n, cls) for n, cls in BUILTIN_POLICIES.items()}
    out.update(found)
    return out


class PassingEnv(Environment, gym.Env):
    """The paper's 3-on-1 passing task (section 4, Figs. 3-5) in pymunk.

    Observation: the discrete state index (``Discrete(61952)``, see :mod:`modlearn_sim_pymunk.spaces`).
    Action: ``Discrete(27)``, ``a = 9 * ix + 3 * iy + iw`` for (x_d, y_d, w_d), each in {-1, 0, +1}
    times ``passer_max_speed`` / ``passer_max_omega``; :meth:`action_map` gives the same velocities
    and holding to the deploy loop (a :class:`modlearn.hardware.Drivable`).

    It is both a ``modlearn.Environment`` (built by the core as ``PassingEnv(config)``) and a
    ``gymnasium.Env`` (``gymnasium.make("modlearn_sim_pymunk:modlearn/Passing3on1-v0", **fields)``;
    keyword arguments other than ``render_mode`` are config fields).
    """

    kind: ClassVar[str] = "pymunk_passing"
    Config: ClassVar[type[PassingConfig]] = PassingConfig
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    n_states: int = N_STATES
    n_actions: int = N_ACTIONS
    state_shape: tuple[int, ...] = STATE_SHAPE
    encode_state = staticmethod(encode_state)
    decode_state = staticmethod(decode_state)
    decode_action = staticmethod(decode_action)

    def __init__(self, config: PassingConfig | None = None, *, render_mode: str | None = None,
                 **overrides: Any) -> None:  # fmt: skip
        if config is None:
            config = self.Config(**overrides)
        elif overrides:
            config = type(config).model_validate({**config.model_dump(), **overrides})
        super().__init__(config)
        self.config: PassingConfig = config
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} not in {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.observation_space = gym_spaces.Discrete(N_STATES)
        self.action_space = gym_spaces.Discrete(N_ACTIONS)
        self._factories = registered_policies()
        self.opponent_policies: tuple[str, ...] = tuple(self._factories)
        if config.opponent_policy not in self._factories:
            raise ValueError(f"opponent_policy {config.opponent_policy!r} not in {self.opponent_policies}")
        speeds = config.passer_max_speed, config.passer_max_omega
        self._velocities = [action_velocity(a, *speeds) for a in range(N_ACTIONS)]  # each action's (x_d, y_d, w_d)
        dt = config.frame_dt
        # per-frame limits of the velocity commands (acceleration x frame period)
        self._passer_dv, self._passer_dw = config.passer_accel * dt, config.passer_angular_accel * dt
        self._opp_dv, self._opp_dw = config.opponent_accel * dt, 4 * config.opponent_accel * dt
        near, far = config.contact_distance - 0.02, config.contact_distance + config.kick_depth
        self._kick_region = near, far, config.kick_half_width  # forward near..far, |left| <= half width
        # the config's numbers the frame reads, as plain attributes (a pydantic field read costs more)
        self._mates = (*config.teammate_left, *config.teammate_right)  # lx, ly, rx, ry
        # the state kernel's constants: mirror d0, where angle bin 0 starts before the ball's bearing, the teammates
        self._state_args = (config.mirror_d0, config.angle_bin_start * _BIN, *self._mates)
        self._field = config.field_width, config.field_length
        self._rr2 = config.reception_radius * config.reception_radius
        self._stop2 = config.ball_stop_speed**2
        self._opp_limits = config.opponent_max_speed, config.opponent_max_omega
        self._step_frames, self._frame_dt, self._max_frames = config.step_frames, dt, config.max_frames
        self._step_cost = config.step_cost
        self.world: World | None = None
        self.view: WorldView | None = None
        self.policy_name = config.opponent_policy
        self._done = True
        self._sink: Callable[[np.ndarray], None] | None = None  # record_frames' receiver of each frame's picture

    # --- trial -------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        """Start a trial; ``options={"opponent_policy": name}`` picks the opponent's policy."""
        gym.Env.reset(self, seed=seed)
        from modlearn_sim_pymunk.kernels import discrete_state
        from modlearn_sim_pymunk.physics import World

        self._discrete_state = discrete_state

        name = (options or {}).get("opponent_policy") or self.config.opponent_policy
        if name not in self._factories:
            self._factories = registered_policies()
            self.opponent_policies = tuple(self._factories)
        if name not in self._factories:
            raise ValueError(f"unknown opponent_policy {name!r}; valid: {', '.join(self.opponent_policies)}")
        cfg = self.config
        passer, ball, opponent = self._start_positions()
        self.world = world = World(cfg, passer, ball, opponent)
        self.view = view = WorldView(
            cfg.field_width, cfg.field_length, cfg.robot_radius, cfg.ball_radius, cfg.opponent_max_speed,
            cfg.opponent_react_delay, cfg.lane_fraction, cfg.teammate_left, cfg.teammate_right,
        )  # fmt: skip
        self.policy_name = name
        self.policy: OpponentPolicy = self._factories[name]()
        self._pv = [0.0, 0.0, 0.0]  # passer's commanded world velocity (after the acceleration limit)
        self._ov = [0.0, 0.0, 0.0]  # opponent's
        self.frames = 0
        self.time = 0.0
        self.kicks = 0
        self._next_kick = 0.0
        self.outcome = PassOutcome.NONE
        self._done = False
        self._read()
        self.policy.reset(view, self.np_random)
        self.state = self._compute_state()
        if self._sink is not None:
            self._sink(self._picture())
        return self.state, self._info()

    def _start_positions(self) -> tuple[tuple[float, float, float], tuple[float, float], tuple[float, float, float]]:
        cfg = self.config
        pn, hn = cfg.start_position_noise, cfg.start_heading_noise
        rng = self.np_random

        def jitter(p: tuple[float, ...], heading: bool) -> tuple[float, ...]:
            x, y = p[0], p[1]
            if pn > 0:
                dx, dy = rng.uniform(-pn, pn, size=2)
                x = min(max(x + dx, cfg.robot_radius), cfg.field_width - cfg.robot_radius)
                y = min(max(y + dy, cfg.robot_radius), cfg.field_length - cfg.robot_radius)
            if not heading:
                return float(x), float(y)
            th = p[2] + (rng.uniform(-hn, hn) if hn > 0 else 0.0)
            return float(x), float(y), float(th)

        return jitter(cfg.passer_start, True), jitter(cfg.ball_start, False), jitter(cfg.opponent_start, True)  # type: ignore[return-value]

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for one camera frame, or (``hold_action``) until the discrete state
        changes, the trial ends or ``hold_max_frames`` frames have passed."""
        if self._done:
            raise RuntimeError("step() called before reset() or after the trial ended")
        vx, vy, w = self._velocities[int(action)]
        start_state = self.state
        step_cost, frame = self._step_cost, self._frame if self._sink is None else self._recorded_frame
        reward = 0.0
        for _ in range(self._step_frames):
            reward -= step_cost
            frame(vx, vy, w)
            if self.outcome is not _RUNNING or self.state != start_state:
                break
        outcome = self.outcome
        if outcome is _RUNNING:
            return self.state, reward, False, False, self._info()
        truncated = outcome is PassOutcome.TIMEOUT
        terminated = not truncated
        if terminated:
            cfg = self.config
            reward += cfg.reward_success if outcome.is_success else cfg.reward_failure
        self._done = True
        return self.state, float(reward), terminated, truncated, self._info()

    def _info(self) -> dict[str, Any]:
        outcome, detail = _INFO_RUNNING if self.outcome is _RUNNING else _INFO_OUTCOME[self.outcome]
        return {
            "outcome": outcome,
            "outcome_detail": detail,
            "opponent_policy": self.policy_name,
            "frames": self.frames,
            "time": self.time,
            "kicks": self.kicks,
        }

    # --- one camera frame --------------------------------------------------------------------

    def _frame(self, tx: float, ty: float, tw: float) -> None:
        """One camera frame with the passer commanded ``(tx, ty, tw)`` (robot frame, an action's velocity)."""
        view, world = self.view, self.world
        assert view is not None and world is not None
        # passer: robot-frame command -> world frame, then the acceleration limit
        th = view.passer[2]
        c, s = cos(th), sin(th)
        pv = self._pv
        _ramp(pv, c * tx - s * ty, s * tx + c * ty, tw, self._passer_dv, self._passer_dw)
        world.passer.drive(pv[0], pv[1], pv[2])
        # opponent: its policy's world-frame command, clipped, then the acceleration limit
        vx, vy, w = self.policy.command(view)
        speed = hypot(vx, vy)
        vmax, wmax = self._opp_limits
        if speed > vmax:
            vx, vy = vx * vmax / speed, vy * vmax / speed
        w = -wmax if w < -wmax else (wmax if w > wmax else w)
        ov = self._ov
        _ramp(ov, vx, vy, w, self._opp_dv, self._opp_dw)
        world.opponent.drive(ov[0], ov[1], ov[2])

        world.step_frame()
        self.frames = frames = self.frames + 1
        self.time = view.time = time = frames * self._frame_dt
        world.read(view.ball, view.ball_velocity, view.passer, view.opponent)
        self.outcome = outcome = self._judge()
        if outcome is _RUNNING:
            self.state = self._compute_state(kick=time >= self._next_kick)
            if frames >= self._max_frames:
                self.outcome = PassOutcome.TIMEOUT
        else:
            self.state = self._compute_state()

    def _recorded_frame(self, tx: float, ty: float, tw: float) -> None:
        """:meth:`_frame`, then its picture to the :meth:`record_frames` sink."""
        self._frame(tx, ty, tw)
        assert self._sink is not None
        self._sink(self._picture())

    def _read(self) -> None:
        """Copy the bodies' poses into the world view (one read of each per frame)."""
        view, world = self.view, self.world
        assert view is not None and world is not None
        world.read(view.ball, view.ball_velocity, view.passer, view.opponent)

    def _judge(self) -> PassOutcome:
        world, view = self.world, self.view
        assert world is not None and view is not None
        events = world.events
        if events.touched_opponent:
            return PassOutcome.INTERCEPTED
        bx, by = view.ball
        kicked = view.kicked
        if kicked:  # a pass is a kick: a ball pushed into a zone is not one (section 4.2)
            lx, ly, rx, ry = self._mates
            if events.touched_mate == 1 or (bx - lx) ** 2 + (by - ly) ** 2 <= self._rr2:
                return PassOutcome.SUCCESS_LEFT
            if events.touched_mate == 2 or (bx - rx) ** 2 + (by - ry) ** 2 <= self._rr2:
                return PassOutcome.SUCCESS_RIGHT
        width, length = self._field
        if not (0.0 <= bx <= width and 0.0 <= by <= length):
            return PassOutcome.OUT_OF_BOUNDS
        if kicked:
            if events.hit_wall:
                return PassOutcome.OUT_OF_BOUNDS
            vx, vy = view.ball_velocity
            if vx * vx + vy * vy < self._stop2:
                return PassOutcome.BALL_STOPPED
        return _RUNNING

    def in_kick_region(self, forward: float, left: float) -> bool:
        """Whether a ball centre at ``(forward, left)`` in the passer's frame is kickable."""
        near, far, half_width = self._kick_region
        return near <= forward <= far and -half_width <= left <= half_width

    def _kick(self) -> None:
        view, world, cfg = self.view, self.world, self.config
        assert view is not None and world is not None
        world.kick(view.passer[2], cfg.kick_speed)
        world.events.hit_wall = False
        view.kicked = True
        self.kicks += 1
        self._next_kick = self.time + cfg.kick_cooldown
        view.ball_velocity[0], view.ball_velocity[1] = world.ball.velocity

    def _compute_state(self, kick: bool = False) -> int:
        """The discrete state of the current frame (:func:`.kernels.discrete_state`, the
        :mod:`.spaces` arithmetic compiled); with ``kick``, first fire the kicker if the ball is in
        the kick region (the kick changes the ball's velocity, not its position, so the state is
        the same either way)."""
        view = self.view
        assert view is not None
        px, py, th = view.passer
        bx, by = view.ball
        ox, oy, _ = view.opponent
        d0, bin0, lx, ly, rx, ry = self._state_args  # (a starred call would cost more)
        state, fwd, left = self._discrete_state(px, py, th, bx, by, ox, oy, hypot(bx - px, by - py),
                                                d0, bin0, lx, ly, rx, ry)  # fmt: skip
        if kick and self.in_kick_region(fwd, left):
            self._kick()
        return state

    def action_map(self) -> ActionMap:
        """How the actions drive a robot (:class:`modlearn.hardware.Drivable`; ``modlearn deploy``
        drives with it): action ``a``'s velocity is :func:`~modlearn_sim_pymunk.spaces.action_velocity`
        at ``passer_max_speed`` and ``passer_max_omega``, held as :meth:`step` holds it (``step_frames``)."""
        return ActionMap(tuple(BodyVelocity(*v) for v in self._velocities), hold_max_frames=self.config.step_frames)

    def state_components(self) -> StateComponents:
        """The current state split into ``(col, row, opp, left, right)``."""
        return decode_state(self.state)

    # --- views -------------------------------------------------------------------------------

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """``rgb_array``: the top view with the passer's omni-camera image beside it."""
        return None if self.render_mode is None else self._picture()

    def record_frames(self, sink: Callable[[np.ndarray], None] | None) -> float | None:
        """Pass ``sink`` the picture of every camera frame (:func:`~modlearn_sim_pymunk.render.render_frame`:
        the top view and the omni-camera image) from the next :meth:`reset` or :meth:`step` on, at
        ``1 / frame_dt`` frames per second; ``None`` stops. Drawing reads the world and changes
        nothing in it: states, rewards and infos are those of an unrecorded trial."""
        self._sink = sink
        return 1.0 / self._frame_dt

    def _picture(self) -> np.ndarray:
        from modlearn_sim_pymunk.render import render_frame

        return render_frame(self)

    def close(self) -> None:
        self.world = None


def _ramp(v: list[float], tx: float, ty: float, tw: float, dv: float, dw: float) -> None:
    """Move the commanded velocity ``v`` toward ``(tx, ty, tw)`` by at most ``dv`` (linear, as a
    vector) and ``dw`` (angular)."""
    ex, ey = tx - v[0], ty - v[1]
    e = hypot(ex, ey)
    if e <= dv:
        v[0], v[1] = tx, ty
    else:
        v[0] += ex * dv / e
        v[1] += ey * dv / e
    ew = tw - v[2]
    v[2] = tw if -dw <= ew <= dw else v[2] + (dw if ew > 0 else -dw)
