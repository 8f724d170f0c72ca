"""bench/mjx_lockstep.py: the expected lockstep cost is exact on known distributions, and a short
run on the C backend records real per-sub-action substeps within the planner's budgets."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.mjx_lockstep import expected_max, lockstep_table  # noqa: E402
from benchmark.physics import params as P  # noqa: E402


def test_expected_max_is_exact():
    # Two equally likely values: the max of 2 draws is 10 unless both are 0 (p = 1/4).
    assert expected_max(np.array([0, 10]), 2) == pytest.approx(7.5)
    assert expected_max(np.array([3, 5, 7]), 1) == pytest.approx(5.0)  # one draw: the mean
    rng = np.random.default_rng(0)
    x = rng.integers(0, 80, 500)
    draws = rng.choice(x, size=(20000, 8)).max(axis=1).mean()  # Monte Carlo agrees
    assert expected_max(x, 8) == pytest.approx(draws, rel=0.01)
    assert expected_max(x, 10**6) == pytest.approx(x.max(), rel=1e-6)


def test_lockstep_table_efficiency_falls_with_batch():
    counts = np.array([[5, 0], [30, 75], [10, 10], [5, 30]])
    t = lockstep_table(counts, [1, 4, 64])
    assert t[0]["efficiency"] == pytest.approx(1.0)
    eff = [r["efficiency"] for r in t]
    assert eff[0] > eff[1] > eff[2] > 0
    assert all(r["one_loop_substeps"] <= r["lockstep_substeps"] + 1e-9 for r in t)
    assert t[-1]["lockstep_substeps"] == pytest.approx(30 + 75, rel=1e-3)


def test_short_run_records_planner_substeps(tmp_path):
    result = ROOT / "bench" / "results" / "mjx_lockstep_pytest.json"
    args = [sys.executable, str(ROOT / "bench" / "mjx_lockstep.py"), "--steps", "40", "--batches",
            "1,16", "--headline", "16", "--tag", "pytest"]  # fmt: skip
    try:
        run = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-2000:]
        last = json.loads(run.stdout.strip().splitlines()[-1])
        assert result.exists()
    finally:
        result.unlink(missing_ok=True)
    assert {"metric", "value", "unit", "baseline", "ratio", "machine"} <= set(last)
    one_action = P.DRAWER_PUSH_STEPS + P.PUSH_SETTLE_STEPS  # the longest sub-action's budget
    for who in ("main", "helper"):
        assert 0 <= last["per_sub_action"][who]["max"] <= one_action
    assert last["baseline"] > 0  # the main agent's expert moves things: substeps happen
    assert last["value"] >= last["baseline"] and last["ratio"] >= 1.0


def test_bad_batches_is_a_clear_error():
    args = [sys.executable, str(ROOT / "bench" / "mjx_lockstep.py"), "--batches", "4,x"]
    run = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "comma-separated integers" in run.stderr
    assert "Traceback" not in run.stderr
