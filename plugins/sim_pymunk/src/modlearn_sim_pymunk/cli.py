"""``modlearn sim render`` and ``modlearn sim record``: pictures of the passing task."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer


class Side(str, Enum):
    left = "left"
    right = "right"


#: the files ``record`` writes (imageio: a gif by pillow, an mp4 by ffmpeg)
VIDEO_SUFFIXES = (".gif", ".mp4")


def _opponent(name: str) -> str:
    """``name`` if it is an opponent policy of the task, else a usage error listing them."""
    from modlearn.registry import did_you_mean

    from modlearn_sim_pymunk.env import registered_policies

    names = list(registered_policies())
    if name not in names:
        raise typer.BadParameter(f"no opponent policy '{name}'; the task has: {', '.join(names)}." + did_you_mean(name, names))
    return name


def _video(path: Path) -> Path:
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise typer.BadParameter(f"'{path}': write a {' or '.join(VIDEO_SUFFIXES)} file")
    return path


def make_app() -> typer.Typer:
    """The ``sim`` command group."""
    app = typer.Typer(help="The pymunk 3-on-1 passing task: pictures and videos.", no_args_is_help=True)

    @app.command()
    def render(
        out: Annotated[Path, typer.Option(help="PNG file to write")] = Path("passing.png"),
        opponent: Annotated[str, typer.Option(help="opponent policy", callback=_opponent)] = "block_left",
        seed: Annotated[int, typer.Option(min=0)] = 0,
        frames: Annotated[int, typer.Option(min=0, help="camera frames to play (scripted pass to the free side) first")] = 0,
    ) -> None:
        """Write a PNG of the top view and the passer's omni-camera image."""
        from modlearn_sim_pymunk.env import PassingEnv
        from modlearn_sim_pymunk.render import render_frame, save_png
        from modlearn_sim_pymunk.scripted import ScriptedPasser

        env = PassingEnv(hold_action=False)
        env.reset(seed=seed, options={"opponent_policy": opponent})
        passer = ScriptedPasser("right" if opponent == "block_left" else "left")
        for _ in range(frames):
            _, _, term, trunc, _ = env.step(passer.act(env))
            if term or trunc:
                break
        typer.echo(save_png(render_frame(env), out))

    @app.command()
    def record(
        out: Annotated[Path, typer.Option(help=".gif or .mp4 file to write", callback=_video)] = Path("passing.gif"),
        opponent: Annotated[str, typer.Option(help="opponent policy", callback=_opponent)] = "block_left",
        side: Annotated[
            Side | None, typer.Option(help="teammate the scripted passer aims at (default: the free side)")
        ] = None,
        seed: Annotated[int, typer.Option(min=0)] = 0,
    ) -> None:
        """Record one trial of the scripted passer as a gif or mp4."""
        from modlearn_sim_pymunk.env import PassingEnv
        from modlearn_sim_pymunk.render import record_trial
        from modlearn_sim_pymunk.scripted import ScriptedPasser

        env = PassingEnv(hold_action=False)
        passer = ScriptedPasser(side.value if side else ("right" if opponent == "block_left" else "left"))
        path, outcome = record_trial(env, passer.act, out, seed=seed, opponent_policy=opponent)
        typer.echo(f"{path}: {outcome.name}")

    return app
