"""Static checks: pyflakes finds no unused names, undefined names or shadowed imports."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_pyflakes_clean():
    p = subprocess.run([sys.executable, "-m", "pyflakes", "rotor_twin", "test", "scripts", "launch"], cwd=ROOT,
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
