"""bench/mcc_ceiling.py: the hand controller's returns that bench/tuning_td3.md and the README quote."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "bench/mcc_ceiling.py", *args], cwd=REPO, capture_output=True, text=True, timeout=120
    )


def test_pumping_reaches_the_flag_at_low_throttle_and_scores_above_full_throttle():
    done = run("--episodes", "10000-10002", "--throttles", "0.1,0.2,1.0")
    assert done.returncode == 0, done.stderr
    table = [line.strip("| ").split(" | ") for line in done.stdout.splitlines()[2:]]
    rows = {cells[1]: cells for cells in table}  # throttle -> episode seeds, throttle, reached, mean, spread
    assert rows["0.1"][2] == "0/3" and float(rows["0.1"][3]) == -1.0  # 999 steps at 0.001 each, no flag
    assert rows["0.2"][2] == rows["1"][2] == "3/3"
    full, low = float(rows["1"][3]), float(rows["0.2"][3])
    assert 90.0 < full < 93.5 < 98.0 < low < 100.0  # 100 less 0.1 a^2 a step: less energy, a higher return


def test_a_bad_seed_list_exits_2_with_one_line():
    done = run("--episodes", "10002-10000")
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "10002-10000" in done.stderr
