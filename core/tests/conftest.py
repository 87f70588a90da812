import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import toys  # noqa: E402


@pytest.fixture
def toy_registry(modlearn_plugins):
    """The installed plugins plus the toy components, as the process-wide registry."""
    return modlearn_plugins.register(toys, name="toys").registry


def make_fake_distribution(root: Path, name: str, module_src: str, ep_name: str | None = None) -> Path:
    """Write an importable module plus a dist-info with a ``modlearn`` entry point under ``root``."""
    (root / f"{name}.py").write_text(module_src)
    info = root / f"{name}-1.2.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text(f"[modlearn]\n{ep_name or name} = {name}\n")
    return root


TOY_CONFIG = """\
name: toy
seed: 1
environment: {kind: toy_corridor, length: 6}
agent:
  predictor: {kind: toy_counts}
  planner: {kind: toy_vi}
  gate: {kind: paper, window: 4, min_evidence: 3, signal_threshold: 0.3, min_trials: 5}
  new_module: {feed_steps: 5, feed_trials: 2}
schedule:
  - {trials: 20, opponent: push}
  - {trials: 20, opponent: pull}
  - {trials: 30, opponent: random}
run: {checkpoint_every: 10}
"""


@pytest.fixture
def toy_dist(tmp_path):
    """A folder to put on PYTHONPATH that makes the toys an installed plugin distribution."""
    root = tmp_path / "site"
    root.mkdir()
    make_fake_distribution(root, "toys", (Path(__file__).parent / "toys.py").read_text())
    return root
