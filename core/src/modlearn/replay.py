"""Watch a trained run: its agent (the last checkpoint, learning off) plays trials in the run's
environment and every simulated frame goes to a video, with a band below it saying what the
agent does (``modlearn replay``, :func:`modlearn.api.replay`).

The environment draws the pictures (:meth:`modlearn.interfaces.Environment.record_frames`: every
camera frame, also those a held action spans); this module adds the band (trial, opponent, the
selected module, the action, the gate's signal per module, how the trial ended) and writes the
video with imageio: ``.mp4`` by ffmpeg (imageio-ffmpeg), ``.gif`` by Pillow. Those and Pillow,
which draws the text, are the optional extra ``modlearn[video]``.

The trials are those of :func:`modlearn.training.evaluate` with the same seeds (trial ``t``
against a policy starts as evaluation's trial ``t`` does), greedy unless ``explore``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np


if TYPE_CHECKING:
    from modlearn.learner import ModularAgent
    from modlearn.plugins import Plugins
    from modlearn.rollout import Step

#: the files a replay writes
VIDEO_SUFFIXES = (".mp4", ".gif")
#: what installs the video writers and the text drawing
VIDEO_EXTRA = "modlearn[video]"
#: the height of the band below each frame [px] (the frame is padded to a multiple of 16 below it)
BAND = 66
#: evaluation's first seed (:func:`modlearn.training.evaluate`)
EVAL_SEED = 10_000

_BACKGROUND = (24, 24, 24)
_TEXT = (235, 235, 235)
_SELECTED = (255, 210, 60)
_BAR = (110, 150, 230)


def check_video_path(path: str | Path) -> Path:
    """``path`` if it names a video this module writes, else a ``ValueError`` saying which do."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"--out {path}: write a {' or '.join(VIDEO_SUFFIXES)} file (told by its suffix)")
    if path.is_dir():
        raise ValueError(f"--out {path}: is a folder; give a file name ending in {' or '.join(VIDEO_SUFFIXES)}")
    return path


def _need(module: str, what: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"{what} needs the '{module.split('.')[0]}' package: pip install '{VIDEO_EXTRA}'") from exc


class VideoWriter:
    """Frames (``H x W x 3`` ``uint8``, all one size) to ``path``: ``.mp4`` (H.264 by ffmpeg through
    imageio, streamed) or ``.gif`` (Pillow, looping; Pillow writes a gif's frames at the end, so they
    are kept until :meth:`close`, each reduced to 256 colours: about ``H x W`` bytes a frame), at
    ``fps``. A missing writer is an ``ImportError`` naming the extra before anything is written."""

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = check_video_path(path)
        self.fps = fps
        self.frames = 0
        self._gif: list[Any] | None = None
        if self.path.suffix.lower() == ".mp4":
            imageio = _need("imageio.v2", "writing .mp4")
            _need("imageio_ffmpeg", "writing .mp4")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = imageio.get_writer(self.path, format="FFMPEG", mode="I", fps=fps, macro_block_size=16)
        else:
            self._image = _need("PIL.Image", "writing .gif")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._gif = []

    def append(self, frame: np.ndarray) -> None:
        if self._gif is None:
            self._writer.append_data(frame)
        else:
            self._gif.append(self._image.fromarray(frame).quantize(256))
        self.frames += 1

    def close(self) -> None:
        if self._gif is None:
            self._writer.close()
        elif self._gif:
            from modlearn.io import atomic_write

            with atomic_write(self.path) as fh:
                self._gif[0].save(fh, format="GIF", save_all=True, append_images=self._gif[1:],
                                  duration=round(1000 / self.fps), loop=0)  # fmt: skip
            self._gif.clear()


class Overlay:
    """Draws the band below a frame: ``lines`` of text and the gate's signal per module (the
    selected module's in yellow), the frame padded to a size H.264 takes (multiples of 16)."""

    def __init__(self) -> None:
        font = _need("PIL.ImageFont", "the replay's text")
        self._draw = _need("PIL.ImageDraw", "the replay's text")
        self._image = _need("PIL.Image", "the replay's text")
        self._font = font.load_default(size=13)

    def __call__(self, frame: np.ndarray, lines: Sequence[str], signal: np.ndarray | None, selected: int) -> np.ndarray:
        h, w = frame.shape[:2]
        height, width = -(-(h + BAND) // 16) * 16, -(-w // 16) * 16
        out = np.empty((height, width, 3), np.uint8)
        out[:] = _BACKGROUND
        out[:h, :w] = frame
        band = self._image.fromarray(out[h:])
        draw = self._draw.Draw(band)
        for i, text in enumerate(lines):
            draw.text((6, 3 + 15 * i), text, fill=_TEXT, font=self._font)
        y = 3 + 15 * len(lines)
        if signal is None or len(signal) == 0:
            draw.text((6, y), "gate signal: none yet", fill=_TEXT, font=self._font)
        else:
            x = 6
            draw.text((x, y), "gate signal:", fill=_TEXT, font=self._font)
            x += int(draw.textlength("gate signal: ", font=self._font))
            top = float(np.max(np.abs(signal))) or 1.0
            for i, v in enumerate(np.asarray(signal, float)):
                color = _SELECTED if i == selected else _TEXT
                label = f"{i}: {v:.3g}"
                draw.text((x, y), label, fill=color, font=self._font)
                span = int(draw.textlength(label, font=self._font))
                bar = max(1, int(span * min(abs(v) / top, 1.0))) if np.isfinite(v) else 0
                draw.rectangle((x, y + 15, x + bar, y + 17), fill=color if i == selected else _BAR)
                x += span + 14
        out[h:] = np.asarray(band)
        return out


def _action_text(env: Any, action: int) -> str:
    action_map = getattr(env, "action_map", None)  # a Drivable environment says what its actions command
    if action_map is None:
        return f"action {action}"
    v = action_map().velocities[action]
    return f"action {action}: vx {v.vx:+.2f} vy {v.vy:+.2f} m/s, w {v.omega:+.2f} rad/s"


def replay(
    run_dir: str | Path, out: str | Path, *, trials: int = 1, opponents: Sequence[str] | None = None,
    explore: bool = False, plugins: Plugins | None = None, on_trial: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Play ``trials`` trials of the run's last checkpoint against each opponent policy of its
    environment (or each of ``opponents``; a name the environment lacks is a ``ValueError`` naming
    those it has, raised before anything is written) and write every frame with its band to
    ``out`` (``.mp4`` or ``.gif``). Greedy unless ``explore``. ``on_trial(record)`` after each trial.

    Returns ``{"out", "frames", "fps", "trials": [{"trial", "opponent", "outcome", "steps",
    "frames", "selected"}]}`` (``selected``: the modules that acted, in order of first use)."""
    from modlearn.learner import derive_seed
    from modlearn.plugins import get_plugins
    from modlearn.rollout import rollout
    from modlearn.training import CONFIG, build, load_run_config, read_checkpoint

    run_dir, out = Path(run_dir), check_video_path(out)
    if int(trials) < 1:
        raise ValueError(f"--trials {trials}: at least 1")
    if not (run_dir / CONFIG).is_file():
        raise ValueError(f"{run_dir}: not a run directory (no {CONFIG})")
    plugins = plugins or get_plugins()
    cfg = load_run_config(run_dir, plugins)
    env, agent, _ = build(cfg, plugins)
    try:
        policies = list(env.opponent_policies)
        unknown = [name for name in opponents or () if name not in policies]
        if unknown:
            raise ValueError(f"--opponent: the environment '{cfg.environment.kind}' has no opponent policy "
                             f"{', '.join(repr(n) for n in unknown)}; it has: {', '.join(policies)}")  # fmt: skip
        pending: list[np.ndarray] = []
        fps = env.record_frames(pending.append)
        if fps is None:
            raise ValueError(f"the environment '{cfg.environment.kind}' draws no pictures (its record_frames gives "
                             "none): it cannot be replayed")  # fmt: skip
        overlay = Overlay()
        writer = VideoWriter(out, fps)
        read_checkpoint(run_dir, agent)
        agent.freeze()
        plan = [(policy, t) for policy in (dict.fromkeys(opponents) if opponents else policies) for t in range(trials)]
        records = []
        recorded = _Recorded(env, agent, overlay, writer, pending)
        try:
            for n, (policy, t) in enumerate(plan, 1):
                # trial t against a policy: evaluation's trial t (modlearn.training.evaluate)
                recorded.start(f"trial {n}/{len(plan)}  opponent {policy}  {'exploring' if explore else 'greedy'}")
                ep = rollout(recorded, agent, EVAL_SEED + t, policy, derive_seed(EVAL_SEED, t), explore=explore,
                             on_step=recorded.observed)  # fmt: skip
                records.append({"trial": t, "opponent": policy, "outcome": ep.detail, "steps": ep.steps,
                                "frames": recorded.frames, "selected": recorded.used})  # fmt: skip
                if on_trial is not None:
                    on_trial(records[-1])
        finally:
            writer.close()
            env.record_frames(None)
    finally:
        env.close()
    return {"out": str(out), "frames": writer.frames, "fps": fps, "trials": records}


class _Recorded:
    """The environment as :func:`~modlearn.rollout.rollout` steps it in a replay: each reset's and
    step's frames (``pending``, filled by ``record_frames``) are written with their band as soon
    as the call returns, before the agent observes the step, so the band names the module that
    chose the action and the signal that chose it."""

    def __init__(self, env: Any, agent: ModularAgent, overlay: Overlay, writer: VideoWriter,
                 pending: list[np.ndarray]) -> None:  # fmt: skip
        self.env, self.agent, self.overlay, self.writer, self.pending = env, agent, overlay, writer, pending
        self.head = ""
        self.frames = 0
        self.signal: np.ndarray | None = None
        self.used: list[int] = []
        self.pending_reset = False

    def start(self, head: str) -> None:
        self.head, self.frames, self.signal, self.used = head, 0, None, []
        self.pending.clear()

    def _flush(self, action_line: str, outcome: str | None = None) -> None:
        module = self.agent.active
        if module not in self.used:
            self.used.append(module)
        for frame in self.pending:
            self.frames += 1
            lines = [f"{self.head}  frame {self.frames}" + (f"  -> {outcome}" if outcome else ""),
                     f"module {module} of {self.agent.n_modules}  {action_line}"]  # fmt: skip
            self.writer.append(self.overlay(frame, lines, self.signal, module))
        self.pending.clear()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        out = self.env.reset(seed=seed, options=options)
        self.pending_reset = True  # drawn once the agent began the trial (its module is known then)
        return out

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        if self.pending_reset:
            self._flush("before the first action")
            self.pending_reset = False
        nxt, reward, terminated, truncated, info = out = self.env.step(action)
        ended = terminated or truncated
        self._flush(_action_text(self.env, action),
                    str(info.get("outcome_detail") or info["outcome"].name.lower()) if ended else None)  # fmt: skip
        return out

    def observed(self, step: Step) -> None:
        """``rollout``'s ``on_step``: the signal the next step's band shows."""
        self.signal = step.result.signal
