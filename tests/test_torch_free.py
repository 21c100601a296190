"""The robot side imports without torch: a second environment (`.venv-libero`, docs/libero.md)
runs simulator, proposer, shield, controller and the edge client with no model extras.

Imported in a subprocess where torch cannot be found (a meta-path finder that refuses it, as a
missing package does; a `sys.modules['torch'] = None` shim also trips scipy's array-API probe).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

# The robot side (issue #20): every module of these packages and these top-level modules.
PACKAGES = ("embodiment", "shield", "propose", "sim", "data", "edge")
MODULES = ("types", "score", "fallback", "controller", "config", "progress")
# data/windows.py turns episodes into the world model's torch training batches (its classes are
# torch Datasets): it belongs to training, and `jepa_shield.data` loads it only on use.
TORCH_SIDE = ("jepa_shield.data.windows",)

_BLOCK = """
import importlib, sys
class _NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError(f"No module named {name!r}")
sys.meta_path.insert(0, _NoTorch())
failed = []
for m in sys.argv[1:]:
    try:
        importlib.import_module(m)
    except Exception as e:
        failed.append(f"{m}: {type(e).__name__}: {e}")
assert "torch" not in sys.modules
print("\\n".join(failed))
sys.exit(1 if failed else 0)
"""


def _robot_side() -> list[str]:
    mods = [f"jepa_shield.{m}" for m in MODULES]
    for pkg in PACKAGES:
        for path in sorted((SRC / "jepa_shield" / pkg).rglob("*.py")):
            parts = path.relative_to(SRC).with_suffix("").parts
            mods.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return [m for m in mods if m not in TORCH_SIDE]


def test_robot_side_lists_every_package() -> None:
    mods = _robot_side()
    assert {"jepa_shield.edge.client", "jepa_shield.sim.env", "jepa_shield.shield.shield",
            "jepa_shield.controller", "jepa_shield.propose.base_policy"} <= set(mods)
    assert len(mods) > 50


def test_robot_side_imports_without_torch() -> None:
    res = subprocess.run([sys.executable, "-c", _BLOCK, *_robot_side()], capture_output=True,
                         text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(SRC)})
    assert res.returncode == 0, f"modules that need torch at import:\n{res.stdout}{res.stderr}"


def test_the_blocker_blocks_torch() -> None:
    """The torch-side module fails under the same blocker, so the check above can fail."""
    res = subprocess.run([sys.executable, "-c", _BLOCK, *TORCH_SIDE], capture_output=True,
                         text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(SRC)})
    assert res.returncode == 1 and "No module named 'torch'" in res.stdout

