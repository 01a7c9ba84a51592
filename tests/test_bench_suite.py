"""bench/suite.py and tune.py keep what a finished run measured: a second run into the same file is refused.

A re-run without --resume used to rewrite the raw file with no results before its first measurement.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_suite_refuses_to_overwrite_finished_measurements(tmp_path):
    raw = tmp_path / "suite.json"
    finished = {"results": [{"row": "td3-mcc", "side": "ours", "seed": 1000, "final_mean": 93.6}]}
    raw.write_text(json.dumps(finished))
    command = [sys.executable, "bench/suite.py", "--rows", "td3-mcc", "--seeds", "1000", "--sides", "ours"]
    done = subprocess.run(
        [*command, "--raw", str(raw), "--out", str(tmp_path / "suite.md")],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--resume" in lines[0] and str(raw) in lines[0], done.stderr
    assert json.loads(raw.read_text()) == finished  # untouched
    assert not (tmp_path / "suite.md").exists()


def test_tuning_refuses_to_overwrite_finished_runs(tmp_path):
    out = tmp_path / "tune.json"
    finished = {"runs": [{"seed": 0, "final_mean": 93.5}]}
    out.write_text(json.dumps(finished))
    command = [sys.executable, "bench/tune.py", "--agent", "td3", "--env", "Pendulum-v1", "--seeds", "0"]
    done = subprocess.run(
        [*command, "--budget", "1000", "--threshold", "none", "--out", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out" in lines[0] and str(out) in lines[0], done.stderr
    assert json.loads(out.read_text()) == finished


def test_a_file_that_is_not_results_is_not_overwritten_either(tmp_path):
    raw = tmp_path / "notes.json"
    raw.write_text("my notes, not JSON")
    command = [sys.executable, "bench/suite.py", "--rows", "td3-mcc", "--seeds", "1000", "--raw", str(raw)]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "not a results file" in done.stderr
    assert raw.read_text() == "my notes, not JSON"
