"""The configuration of the 3-on-1 passing task (units: metres, kilograms, seconds, radians)."""

from __future__ import annotations

import math

from modlearn import ComponentConfig
from pydantic import Field, model_validator

Point = tuple[float, float]
Pose = tuple[float, float, float]


class PassingConfig(ComponentConfig):
    """Every number of the task. The world frame has x across the field (left to right, seen
    from the passer's end) and y along it; the passer's end is y = 0. Angles are counter-clockwise
    from +x, so a robot facing the far end has heading pi/2."""

    # --- field and bodies
    field_width: float = Field(4.0, gt=0, description="field size along x [m]")
    field_length: float = Field(5.0, gt=0, description="field size along y [m]")
    wall_thickness: float = Field(0.05, gt=0, description="radius of the wall segments [m]")
    wall_elasticity: float = Field(0.6, ge=0, le=1)
    robot_radius: float = Field(0.2, gt=0, description="all four robots are discs of this radius [m]")
    robot_mass: float = Field(10.0, gt=0, description="[kg]")
    ball_radius: float = Field(0.1, gt=0, description="[m]")
    ball_mass: float = Field(0.45, gt=0, description="[kg]")
    ball_elasticity: float = Field(0.7, ge=0, le=1)
    ball_deceleration: float = Field(0.4, ge=0, description="rolling resistance: constant deceleration [m/s^2]")
    ball_stop_speed: float = Field(0.05, gt=0, description="a kicked ball slower than this has stopped [m/s]")

    # --- start positions (Fig. 5)
    passer_start: Pose = (2.0, 0.7, math.pi / 2)
    ball_start: Point = (2.0, 1.25)
    opponent_start: Pose = (2.0, 2.4, -math.pi / 2)
    teammate_left: Point = (0.8, 2.8)
    teammate_right: Point = (3.2, 2.8)
    start_position_noise: float = Field(0.0, ge=0, description="uniform +- noise on start x, y [m]")
    start_heading_noise: float = Field(0.0, ge=0, description="uniform +- noise on start headings [rad]")

    # --- robots' drive (omni-directional; commands in the robot frame)
    passer_max_speed: float = Field(0.8, gt=0, description="|x_d| = |y_d| for actions +-1 [m/s]")
    passer_max_omega: float = Field(2.0, gt=0, description="|w_d| for actions +-1 [rad/s]")
    passer_accel: float = Field(3.0, gt=0, description="linear acceleration limit [m/s^2]")
    passer_angular_accel: float = Field(12.0, gt=0, description="angular acceleration limit [rad/s^2]")
    opponent_max_speed: float = Field(1.5, gt=0, description="[m/s]")
    opponent_max_omega: float = Field(3.0, gt=0, description="[rad/s]")
    opponent_accel: float = Field(3.0, gt=0, description="[m/s^2]")
    drive_force_factor: float = Field(
        2.0, gt=0, description="joint force limit as a multiple of mass * accel (how hard a robot can push)"
    )

    # --- kicker
    kick_speed: float = Field(2.5, gt=0, description="ball speed right after a kick [m/s]")
    kick_depth: float = Field(0.1, gt=0, description="kick region depth in front of the contact point [m]")
    kick_half_width: float = Field(0.14, gt=0, description="kick region half width [m]")
    kick_cooldown: float = Field(0.5, ge=0, description="[s]")

    # --- outcomes and reward
    reception_radius: float = Field(0.6, gt=0, description="reception zone around a teammate [m]")
    reward_success: float = 1.0
    reward_failure: float = 0.0
    step_cost: float = Field(0.002, ge=0, description="subtracted per camera frame")

    # --- timing
    frame_dt: float = Field(0.033, gt=0, description="camera frame period = decision period [s]")
    substeps: int = Field(4, ge=1, description="physics steps per camera frame")
    max_frames: int = Field(300, ge=1, description="frames per trial before TIMEOUT (300 x 33 ms = 9.9 s)")
    hold_action: bool = Field(True, description="repeat an action over frames until the discrete state changes")
    hold_max_frames: int = Field(10, ge=1, description="cap on frames per held step")

    @property
    def step_frames(self) -> int:
        """The most camera frames one step covers: ``hold_max_frames`` with ``hold_action``, else 1."""
        return self.hold_max_frames if self.hold_action else 1

    # --- omni-directional camera
    mirror_d0: float = Field(1.6, gt=0, description="r = d / (d + d0): image radius (1 = rim) of ground distance d")
    angle_bin_start: float = Field(
        0.5,
        ge=0,
        lt=1,
        description="where angle bin 0 starts, in bins before the ball's bearing: 0.5 centres it on the ball, "
        "0 starts it at the ball (bin 0 = 0..45 degrees counter-clockwise, bin 7 = the 45 degrees clockwise)",
    )

    # --- opponent
    opponent_policy: str = Field("block_left", description="policy when reset() names none")
    opponent_react_delay: float = Field(0.0, ge=0, description="time before the opponent leaves its start [s]")
    lane_fraction: float = Field(0.5, gt=0, lt=1, description="where on the ball->teammate lane a blocker stands")

    @model_validator(mode="after")
    def _inside_field(self) -> PassingConfig:
        for name in ("passer_start", "ball_start", "opponent_start", "teammate_left", "teammate_right"):
            x, y = getattr(self, name)[:2]
            if not (0 < x < self.field_width and 0 < y < self.field_length):
                raise ValueError(f"{name} {getattr(self, name)} is outside the field")
        return self

    @property
    def contact_distance(self) -> float:
        """Centre distance at which the ball touches a robot."""
        return self.robot_radius + self.ball_radius

    @property
    def substep_dt(self) -> float:
        return self.frame_dt / self.substeps
