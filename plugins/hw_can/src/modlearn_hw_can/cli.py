"""``modlearn can monitor`` (decode the bus with the DBCs) and ``modlearn can emulate``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer


def _drive_config(config: Path | None, interface: str | None, channel: str | None, profile: str | None):  # noqa: ANN202
    """The drive section of a deploy YAML (or defaults), with command-line overrides."""
    from modlearn.config import ConfigError, read_yaml

    from modlearn_hw_can.config import CanDriveConfig

    data: dict = {}
    if config is not None:
        try:
            doc, _ = read_yaml(config)
        except ConfigError as exc:
            print(exc)
            raise typer.Exit(2) from None
        data = dict((doc or {}).get("drive", {}) if isinstance(doc, dict) else {})
        data.pop("kind", None)
    for key, value in (("interface", interface), ("channel", channel), ("profile", profile)):
        if value is not None:
            data[key] = value
    try:
        return CanDriveConfig.model_validate(data)
    except Exception as exc:
        print(f"{config or 'drive'}: invalid drive config: {exc}")
        raise typer.Exit(2) from None


ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", help="a deploy YAML; its 'drive' section is used")]
IfaceOpt = Annotated[str | None, typer.Option("--interface", help="python-can interface (socketcan, virtual, ...)")]
ChanOpt = Annotated[str | None, typer.Option("--channel", help="bus channel, e.g. vcan0")]
ProfOpt = Annotated[str | None, typer.Option("--profile", help="generic or odrive")]
DurOpt = Annotated[float | None, typer.Option("--duration", help="stop after this many seconds")]


def make_app() -> typer.Typer:
    app = typer.Typer(help="CAN bus tools: decode the bus, emulate the motor controllers.", no_args_is_help=True)

    @app.command("monitor")
    def monitor(config: ConfigOpt = None, interface: IfaceOpt = None, channel: ChanOpt = None,
                profile: ProfOpt = None, duration: DurOpt = None) -> None:  # fmt: skip
        """Print every frame on the bus, decoded with both DBCs where they know it."""
        import can

        from modlearn_hw_can.protocol import describe, make_codec, open_bus

        cfg = _drive_config(config, interface, channel, profile)
        codecs = [make_codec(cfg), make_codec(cfg.model_copy(update={"profile": "odrive" if cfg.profile == "generic" else "generic"}))]
        end = time.monotonic() + duration if duration else None
        bus = open_bus(cfg)
        try:
            while end is None or time.monotonic() < end:
                msg = bus.recv(timeout=0.2)
                if msg is not None:
                    print(describe(msg, codecs), flush=True)
        except KeyboardInterrupt:
            pass
        except can.CanError as exc:
            print(f"bus error: {exc}")
            raise typer.Exit(1) from None
        finally:
            bus.shutdown()

    @app.command("emulate")
    def emulate(config: ConfigOpt = None, interface: IfaceOpt = None, channel: ChanOpt = None,
                profile: ProfOpt = None, duration: DurOpt = None) -> None:  # fmt: skip
        """Run the motor-controller emulator on the bus (another process needs SocketCAN vcan or hardware;
        the 'virtual' interface reaches only this process)."""
        from modlearn_hw_can.emulator import MotorControllerEmulator

        cfg = _drive_config(config, interface, channel, profile)
        emu = MotorControllerEmulator(cfg)
        emu.start()
        print(f"emulating {cfg.profile} controller(s) for {len(cfg.kinematics.wheel_angles_deg)} wheels on "
              f"{cfg.interface}:{cfg.channel}; Ctrl-C to stop", flush=True)  # fmt: skip
        end = time.monotonic() + duration if duration else None
        try:
            while end is None or time.monotonic() < end:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            emu.stop()
        print(f"kicks {emu.kicks}, watchdog trips {emu.watchdog_trips}, frames {dict(emu.counters)}")

    return app
