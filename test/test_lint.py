"""The lint configuration (ruff.toml) passes on the whole repository.

ruff runs as a subprocess (a second or two, no DDS), so the test is in the
quick tier under the ``lint`` marker: the tier guard of test/conftest.py lets
exactly the ruff executable through there.  ``pytest -m lint`` runs it alone.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import REPO

pytestmark = pytest.mark.lint


def _ruff() -> str:
    """The ruff of this interpreter's environment (requirements-test.txt), else the one on PATH."""
    beside = Path(sys.executable).with_name("ruff")
    found = str(beside) if beside.is_file() else shutil.which("ruff")
    if found is None:
        pytest.fail("ruff is not installed: pip install -r requirements-test.txt (scripts/setup.sh --test)")
    return found


def test_ruff_passes_on_the_repository():
    proc = subprocess.run([_ruff(), "check", "--no-cache", "--output-format", "concise", "."], cwd=REPO,
                          capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f"ruff check . found:\n{proc.stdout[-5000:]}{proc.stderr[-2000:]}"
