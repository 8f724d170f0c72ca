"""The one linter and formatter (ruff, from the dev extra) passes on the whole tree."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args], cwd=ROOT, capture_output=True, text=True
    )


@pytest.fixture(scope="module", autouse=True)
def _needs_ruff():
    if _ruff("--version").returncode != 0:
        pytest.skip("ruff is not installed (pip install -e '.[dev]')")


def test_ruff_check_passes():
    done = _ruff("check", ".")
    assert done.returncode == 0, done.stdout + done.stderr


def test_ruff_format_check_passes():
    done = _ruff("format", "--check", ".")
    assert done.returncode == 0, done.stdout + done.stderr
