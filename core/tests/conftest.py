import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from toys import ToyPlugin  # noqa: E402


@pytest.fixture
def toy_registry(modlearn_plugins):
    """The installed plugins plus the toy components, as the process-wide registry."""
    return modlearn_plugins.register(ToyPlugin(), name="toys").registry


def make_fake_distribution(root: Path, name: str, module_src: str, ep_name: str | None = None) -> Path:
    """Write an importable module plus a dist-info with a ``modlearn`` entry point under ``root``."""
    (root / f"{name}.py").write_text(module_src)
    info = root / f"{name}-1.2.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text(f"[modlearn]\n{ep_name or name} = {name}\n")
    return root
