"""bench/suite.py and tune.py keep what a finished run measured: a second run into the same file is refused.

A re-run without --resume used to rewrite the raw file with no results before its first measurement.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def refusal(*args: str) -> str:
    """Run a bench script that must refuse to start: exit 2 with one line on stderr, which is returned."""
    done = subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    return lines[0]


def test_the_suite_refuses_to_overwrite_finished_measurements(tmp_path):
    raw = tmp_path / "suite.json"
    finished = {"results": [{"row": "td3-mcc", "side": "ours", "seed": 1000, "final_mean": 93.6}]}
    raw.write_text(json.dumps(finished))
    line = refusal(
        "bench/suite.py", "--rows", "td3-mcc", "--seeds", "1000", "--sides", "ours",
        "--raw", str(raw), "--out", str(tmp_path / "suite.md"),
    )  # fmt: skip
    assert "--resume" in line and str(raw) in line
    assert json.loads(raw.read_text()) == finished  # untouched
    assert not (tmp_path / "suite.md").exists()


def test_tuning_refuses_to_overwrite_finished_runs(tmp_path):
    out = tmp_path / "tune.json"
    finished = {"runs": [{"seed": 0, "final_mean": 93.5}]}
    out.write_text(json.dumps(finished))
    line = refusal(
        "bench/tune.py", "--agent", "td3", "--env", "Pendulum-v1", "--seeds", "0",
        "--budget", "1000", "--threshold", "none", "--out", str(out),
    )  # fmt: skip
    assert "--out" in line and str(out) in line
    assert json.loads(out.read_text()) == finished


def test_a_file_that_is_not_results_is_not_overwritten_either(tmp_path):
    raw = tmp_path / "notes.json"
    raw.write_text("my notes, not JSON")
    line = refusal("bench/suite.py", "--rows", "td3-mcc", "--seeds", "1000", "--raw", str(raw))
    assert "not a results file" in line
    assert raw.read_text() == "my notes, not JSON"
