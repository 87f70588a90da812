"""`modlearn replay` and modlearn.api.replay (issue 20, item 1): a short run on the real passing
task, its agent on video (every camera frame, the band of what it does), read back with imageio;
the bad inputs each one message, nothing written."""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from modlearn import api
from modlearn.learner import derive_seed
from modlearn.replay import BAND, EVAL_SEED, VIDEO_EXTRA, VIDEO_SUFFIXES, check_video_path
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
#: the paper's task and learner, 20 trials against block_right (a few seconds): the agent passes against it
#: (with 10 more against block_left, the one module's model changed by them, its greedy replay timed out)
SHORT = ["schedule=[{trials: 20, opponent: block_right}]"]


def cli(*args: str):
    from modlearn.cli import build_app

    return CliRunner().invoke(build_app(), list(args))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return api.train(ROOT / "examples" / "passing.yaml", run_dir=tmp_path_factory.mktemp("replay") / "run",
                     overrides=SHORT).directory  # fmt: skip


@pytest.fixture(scope="module")
def mp4(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "agent.mp4"
    res = cli("replay", str(run_dir), "--out", str(out), "--opponent", "block_right", "--trials", "2")
    assert res.exit_code == 0, res.output
    return out, res.output


def plain_trial(run_dir: Path, policy: str, t: int) -> dict:
    """Trial ``t`` against ``policy`` as evaluation plays it, nothing recorded: the frames it
    simulates, how it ends, and the picture of its start."""
    from modlearn.plugins import get_plugins
    from modlearn.training import build, load_run_config, read_checkpoint

    plugins = get_plugins()
    env, agent, _ = build(load_run_config(run_dir, plugins), plugins)
    read_checkpoint(run_dir, agent)
    agent.freeze()
    state, _ = env.reset(seed=derive_seed(EVAL_SEED, t), options={"opponent_policy": policy})
    env.render_mode = "rgb_array"
    first = env.render()
    agent.begin_trial(EVAL_SEED + t, policy)
    while True:
        action = agent.act(state, explore=False)
        nxt, reward, term, trunc, info = env.step(action)
        agent.observe(state, action, nxt, reward, term)
        state = nxt
        if term or trunc:
            return {"frames": info["frames"], "outcome": info["outcome_detail"], "first": first}


def text_pixels(band: np.ndarray) -> int:
    """Pixels of the band's light text on its dark ground."""
    return int((band.min(axis=2) > 150).sum())


def test_every_camera_frame_with_the_band(run_dir, mp4):
    out, printed = mp4
    frames = imageio.mimread(out, memtest=False)
    plain = [plain_trial(run_dir, "block_right", t) for t in range(2)]
    # every simulated frame, the trial's start included; recording changes no trial
    assert len(frames) == sum(p["frames"] + 1 for p in plain) >= 60
    assert printed.count("block_right: success_left") == 2 == sum(p["outcome"] == "success_left" for p in plain)
    assert f"wrote {out}: 2 trials, {len(frames)} frames at 30.3 fps" in printed
    h, w = plain[0]["first"].shape[:2]
    first = frames[0].astype(int)
    assert first.shape[0] >= h + BAND and first.shape[0] % 16 == first.shape[1] % 16 == 0
    # above the band: the environment's own picture (H.264 is lossy: close, not equal)
    assert np.abs(first[:h, :w] - plain[0]["first"]).mean() < 6
    # the band: text on a dark ground, where a frame without the overlay has nothing
    band = frames[0][h:]
    assert text_pixels(band) > 300 and np.median(band) < 60
    assert text_pixels(np.zeros_like(band)) == 0
    # it changes as the trial goes on (the frame count, the action, the outcome at the end)
    assert np.abs(frames[-1][h:].astype(int) - band).sum() > 0
    # after the gate's first decision, the selected module's signal is drawn in yellow
    last = frames[-1][h:]
    yellow = (last[..., 0] > 180) & (last[..., 1] > 150) & (last[..., 2] < 120)
    assert yellow.sum() > 20


def test_a_gif_through_the_api(run_dir, tmp_path):
    res = api.replay(run_dir, tmp_path / "agent.gif", opponent="block_right")
    frames = imageio.mimread(tmp_path / "agent.gif", memtest=False)
    assert res["frames"] == len(frames) == res["trials"][0]["frames"] >= 30
    assert res["trials"][0] == {"trial": 0, "opponent": "block_right", "outcome": "success_left", "steps":
                                res["trials"][0]["steps"], "frames": len(frames), "selected": [0]}  # fmt: skip
    h = plain_trial(run_dir, "block_right", 0)["first"].shape[0]
    assert text_pixels(np.asarray(frames[-1])[h:, :, :3]) > 300


def test_an_opponent_the_environment_lacks(run_dir, tmp_path):
    out = tmp_path / "x.mp4"
    res = cli("replay", str(run_dir), "--out", str(out), "--opponent", "nobody")
    assert res.exit_code == 2
    assert res.output.strip() == ("error: --opponent: the environment 'pymunk_passing' has no opponent policy "
                                  "'nobody'; it has: block_left, block_right, mark_passer, chase_ball, stand_still, mark_left, mark_right")
    assert not out.exists()


@pytest.mark.parametrize("name", ["x.avi", "x", "x.mp4.txt"])
def test_an_unknown_suffix(run_dir, tmp_path, name):
    res = cli("replay", str(run_dir), "--out", str(tmp_path / name))
    assert res.exit_code == 2
    assert res.output.strip() == f"error: --out {tmp_path / name}: write a .mp4 or .gif file (told by its suffix)"
    assert list(tmp_path.iterdir()) == []


def test_a_missing_run(tmp_path):
    res = cli("replay", str(tmp_path / "nope"), "--out", str(tmp_path / "x.mp4"))
    assert res.exit_code == 2 and res.output.strip() == f"{tmp_path / 'nope'}: not a run directory (no config.yaml)"
    with pytest.raises(ValueError, match="not a run directory"):
        api.replay(tmp_path / "nope", tmp_path / "x.mp4")


def test_a_missing_writer_names_the_extra(run_dir, tmp_path, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "imageio_ffmpeg", None)  # as if not installed
    res = cli("replay", str(run_dir), "--out", str(tmp_path / "x.mp4"))
    assert res.exit_code == 2
    assert res.output.strip() == f"error: writing .mp4 needs the 'imageio_ffmpeg' package: pip install '{VIDEO_EXTRA}'"
    assert not (tmp_path / "x.mp4").exists()


@given(st.text(min_size=1, max_size=12).filter(lambda s: "/" not in s and "\0" not in s and s not in (".", "..")))
def test_the_suffix_decides(name):
    path = Path("videos") / name
    if path.suffix.lower() in VIDEO_SUFFIXES:
        assert check_video_path(path) == path
    else:
        with pytest.raises(ValueError, match=r"write a \.mp4 or \.gif file"):
            check_video_path(path)


def test_the_band_marks_the_selected_module_among_several():
    from modlearn.replay import Overlay

    frame = np.full((100, 250, 3), 90, np.uint8)
    draw = Overlay()
    out = {k: draw(frame, ["trial 1/1", "module 1 of 3"], np.array([0.2, 0.9, -0.4]), k)[100:] for k in (0, 2)}
    assert out[0].shape == (BAND + 10, 256, 3)  # padded to multiples of 16
    yellow = {k: np.argwhere((b[..., 0] > 180) & (b[..., 1] > 150) & (b[..., 2] < 120))[:, 1] for k, b in out.items()}
    assert len(yellow[0]) > 20 and len(yellow[2]) > 20
    assert yellow[0].max() < yellow[2].min()  # module 0's label and bar left of module 2's
