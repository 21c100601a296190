"""benchmarks/compare_shield.py: runs both trees and refuses to compare different verdicts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "compare_shield.py"


@pytest.mark.slow
def test_compares_this_tree_with_a_revision() -> None:
    """Against HEAD (the same code, compiled afresh in its own worktree): every embodiment gets a
    row, the verdicts agree, and the temporary worktree is removed afterwards."""
    def worktrees() -> list[str]:  # paths only: HEAD may move while the benchmark runs
        out = subprocess.run(["git", "-C", str(ROOT), "worktree", "list", "--porcelain"],
                             capture_output=True, text=True, check=True).stdout
        return sorted(line for line in out.splitlines() if line.startswith("worktree "))

    before = worktrees()
    done = subprocess.run([sys.executable, str(SCRIPT), "--against", "HEAD", "--rounds", "2",
                           "--reps", "2"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if "->" in line]
    from jepa_shield.embodiment import builtin_names

    assert sorted(line.split()[0] for line in rows) == sorted(builtin_names())
    assert done.stdout.rstrip().endswith("same verdicts")
    assert worktrees() == before


def test_requires_a_revision() -> None:
    done = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True, timeout=60)
    assert done.returncode != 0 and "--against" in done.stderr
