"""The CAN drive passes modlearn's drive check (check_drive) on simulated time, against ODrive
CAN Simple axes (the measured velocity is their encoder feedback) and against the generic
controller (what reached it: its last WHEEL_CMD through the forward kinematics; its e-stop
latched until CLEAR_ERRORS with Clear_Estop, as ``dbc/generic.dbc`` says)."""

from __future__ import annotations

from modlearn.hardware import BodyVelocity
from modlearn.testing import check_drive
from modlearn_hw_can.config import CanDriveConfig
from modlearn_hw_can.drive import CanDrive


def test_odrive_profile_passes_the_kit(sim_odrive):
    config = CanDriveConfig(profile="odrive")

    def make(clock):
        return CanDrive(config, bus_factory=sim_odrive(clock).bus, threads=False, clock=clock)

    check_drive(make, tol=1e-5)  # the encoder's float32


def test_generic_profile_passes_the_kit(sim_generic):
    class Controller(sim_generic):
        def receive(self, msg):
            super().receive(msg)
            try:
                f = self.codec.decode(msg, self.p.DEVICE)
            except self.p.Ignored:
                return
            if f.name == "CLEAR_ERRORS" and f.signals["Clear_Estop"]:
                self.estop = False

    config = CanDriveConfig(profile="generic")
    rig: dict = {}

    def make(clock):
        rig["sim"] = Controller(clock, config)
        rig["drive"] = CanDrive(config, bus_factory=rig["sim"].bus, threads=False, clock=clock)
        return rig["drive"]

    def sent():
        if not rig["sim"].commands:
            return None
        kin = rig["drive"].kin
        return BodyVelocity(*kin.body_velocity(kin.from_motor(rig["sim"].commands[-1][1])))  # motor rad/s

    check_drive(make, sent=sent, tol=1e-2)  # the DBC's 0.01 rad/s resolution
