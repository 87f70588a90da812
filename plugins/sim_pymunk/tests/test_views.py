"""The top view, the omni-camera image, PNG/gif/mp4 output and the sim commands."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import modlearn_sim_pymunk.plugin as plugin
import numpy as np
import typer
from modlearn_sim_pymunk import PassingEnv, PassOutcome
from modlearn_sim_pymunk.render import BALL, omni_view, record_trial, save_png, top_view
from modlearn_sim_pymunk.scripted import ScriptedPasser
from typer.testing import CliRunner


def test_rgb_array_and_omni_image(tmp_path: Path) -> None:
    env = PassingEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    omni = omni_view(env)
    ball_px = np.argwhere(np.all(omni == BALL, axis=2))
    assert len(ball_px) > 0
    row, col = ball_px.mean(axis=0)
    assert row < omni.shape[0] / 2 and abs(col - omni.shape[1] / 2) < 3  # the ball is straight ahead: up
    assert np.all(top_view(env) == top_view(env))
    path = save_png(frame, tmp_path / "f.png")
    assert iio.imread(path).shape == frame.shape
    assert PassingEnv().render() is None  # no render_mode, no picture


def test_record_gif_and_mp4(tmp_path: Path) -> None:
    env = PassingEnv(hold_action=False)
    path, outcome = record_trial(env, ScriptedPasser("right").act, tmp_path / "t.gif", opponent_policy="block_left",
                                 every=3)  # fmt: skip
    assert outcome is PassOutcome.SUCCESS_RIGHT and path.stat().st_size > 0
    path, _ = record_trial(env, ScriptedPasser("left").act, tmp_path / "t.mp4", opponent_policy="block_right", every=3)
    assert path.stat().st_size > 0


def test_sim_commands(tmp_path: Path) -> None:
    app = typer.Typer()
    plugin.modlearn_register_commands(app)

    @app.callback()
    def main() -> None:
        """modlearn"""

    runner = CliRunner()
    out = tmp_path / "x.png"
    result = runner.invoke(app, ["sim", "render", "--out", str(out), "--frames", "20"])
    assert result.exit_code == 0, result.output
    assert out.exists()
    gif = tmp_path / "x.gif"
    result = runner.invoke(app, ["sim", "record", "--out", str(gif), "--opponent", "block_right"])
    assert result.exit_code == 0, result.output
    assert "SUCCESS_LEFT" in result.output and gif.exists()
