"""The bench scripts, each run as a user runs it (a subprocess).

bench/suite.py and tune.py keep what a finished run measured: a second run into the same file is refused (a
re-run without --resume used to rewrite the raw file with no results before its first measurement).
bench/mcc_ceiling.py gives the hand controller's returns that bench/tuning_td3.md and the README quote.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=120)


def refusal(*args: str) -> str:
    """Run a bench script that must refuse to start: exit 2 with one line on stderr, which is returned."""
    done = run(*args)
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


def test_a_resume_that_would_drop_finished_measurements_is_refused(tmp_path):
    raw = tmp_path / "suite.json"
    finished = {"results": [{"row": "td3-mcc", "side": "ours", "seed": s, "budget": 300000, "episodes": 20,
                             "final_mean": 93.6} for s in (1000, 1001)]}  # fmt: skip
    raw.write_text(json.dumps(finished))
    line = refusal(
        "bench/suite.py", "--rows", "td3-mcc", "--seeds", "1000", "--sides", "ours", "--resume",
        "--raw", str(raw), "--out", str(tmp_path / "suite.md"),
    )  # fmt: skip
    assert "td3-mcc ours 1001" in line and "--seeds" in line
    assert json.loads(raw.read_text()) == finished  # untouched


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


def test_pumping_reaches_the_flag_at_low_throttle_and_scores_above_full_throttle():
    done = run("bench/mcc_ceiling.py", "--episodes", "10000-10002", "--throttles", "0.1,0.2,1.0")
    assert done.returncode == 0, done.stderr
    table = [line.strip("| ").split(" | ") for line in done.stdout.splitlines()[2:]]
    rows = {cells[1]: cells for cells in table}  # throttle -> episode seeds, throttle, reached, mean, spread
    assert rows["0.1"][2] == "0/3" and float(rows["0.1"][3]) == -1.0  # 999 steps at 0.001 each, no flag
    assert rows["0.2"][2] == rows["1"][2] == "3/3"
    full, low = float(rows["1"][3]), float(rows["0.2"][3])
    assert 90.0 < full < 93.5 < 98.0 < low < 100.0  # 100 less 0.1 a^2 a step: less energy, a higher return


def test_a_bad_seed_list_exits_2_with_one_line():
    assert "10002-10000" in refusal("bench/mcc_ceiling.py", "--episodes", "10002-10000")


def test_tuning_refuses_an_sb3_bar_rl_zoo3_has_no_entry_for(tmp_path):
    out = tmp_path / "tune.json"
    line = refusal(
        "bench/tune.py", "--agent", "actor-critic", "--env", "Pendulum-v1", "--seeds", "0",
        "--budget", "1000", "--threshold", "none", "--sb3", "dqn", "--out", str(out),
    )  # fmt: skip
    assert "dqn" in line and "Pendulum-v1" in line and "CartPole-v1" in line
    assert not out.exists()


@pytest.mark.slow
def test_the_speed_benchmark_hands_set_values_to_our_agent():
    """--set reaches the agent of each variant: a valid change gives its row, a bad one its error."""
    base = ["bench/offpolicy_speed.py", "--algos", "td3", "--steps", "20", "--repeats", "1"]
    base += ["--variants", "float32", "--no-sb3"]
    done = run(*base, "--set", "batch_size=32", "--set", "hidden=[16,16]")
    assert done.returncode == 0, done.stderr
    assert 'ours with {"batch_size": 32, "hidden": [16, 16]}' in done.stdout
    assert "| td3 | ours (float32) |" in done.stdout
    refused = run(*base, "--set", "batch_size=0")
    assert "batch_size" in refused.stdout + refused.stderr
    assert "| td3 | ours (float32) |" not in refused.stdout


def test_a_malformed_set_value_exits_2_with_one_line():
    assert "--set" in refusal("bench/offpolicy_speed.py", "--set", "batch_size")
    assert "dtype_policy" in refusal("bench/offpolicy_speed.py", "--set", "dtype_policy=float32")


def bench_eval(code: str) -> Any:
    """The value of `code`, run with bench/ on the path as its scripts run (bench's `common` is no module of
    ours, so it never enters the test process)."""
    program = f"import json; print(json.dumps({code}))"
    done = subprocess.run([sys.executable, "-c", program], cwd=REPO / "bench", capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def run_record(seed: int, side: str, steps: int, seconds: float) -> dict[str, Any]:
    return {"seed": seed, "side": side, "solved": True, "solve_steps": steps, "solve_seconds": seconds,
            "num_timesteps": steps, "train_seconds": seconds}  # fmt: skip


def test_a_comparison_with_a_failed_run_is_not_judged():
    """A failed run's steps are unknown: left out of the medians, ours would look 0.88x SB3's and 'met'
    (2,500-15,000 steps against 10,000), where the run counted at its cap would make it 1.25x."""
    steps = {1000: 2500, 1001: 5000, 1002: 12500, 1003: 15000}
    runs = [run_record(s, "ours", n, n / 5000) for s, n in steps.items()]
    runs += [{"seed": 1004, "side": "ours", "error": "timed out after 600 s"}]
    runs += [run_record(s, "sb3", 10_000, 2.0) for s in range(1000, 1005)]
    text = bench_eval(f"__import__('report').comparison('ac', {runs!r}, 2500, 20)")
    assert "4/5 (1 failed)" in text
    assert "not judged: 1 failed measurement(s)" in text and "| met" not in text


def test_a_ratio_is_printed_with_the_digits_that_tell_it_from_its_bound():
    shown = bench_eval(
        "[__import__('common').ratio_text(r, b) for r, b in ((0.504, 0.5), (0.5, 0.5), (0.47, 0.5))]"
    )
    assert shown == ["0.504x", "0.50x", "0.47x"]


def test_no_margin_is_judged_on_the_mean_the_target_is_on():
    """Twelve seeds, one low: the IQM's interval clears 93.5 (93.92), the mean's does not (93.23)."""
    finals = [94.1, 94.0, 94.0, 93.9, 94.1, 94.0, 93.9, 94.0, 94.1, 94.0, 93.9, 91.0]
    code = (
        "(lambda s: s.verdict(__import__('suite_rows').BY_ID['td3-mcc'], "
        f"s.side_cells([{{'seed': i, 'final_mean': m, 'num_timesteps': 1, 'train_seconds': 1.0}} "
        f"for i, m in enumerate({finals!r})], list(range(12)), 30.0)[1], "
        "{'n_ok': 12, 'seconds': 10.0}, 12))(__import__('suite'))"
    )
    assert "no margin" in bench_eval(code)


def test_a_resume_keeps_a_failed_measurement(tmp_path):
    """A failure stays in the results (docs/evaluation.md); only --retry-failed runs it again."""
    raw = tmp_path / "suite.json"
    failed = {"row": "td3-mcc", "side": "ours", "seed": 1000, "budget": 1, "episodes": 1, "error": "crashed"}
    raw.write_text(json.dumps({"machine": {"date": "2026-12-25 04:00 UTC"}, "results": [failed]}))
    args = [
        "bench/suite.py",
        "--rows",
        "td3-mcc",
        "--seeds",
        "1000",
        "--sides",
        "ours",
        "--steps",
        "1",
        "--episodes",
        "1",
        "--timeout",
        "60",
        "--raw",
        str(raw),
        "--out",
        str(tmp_path / "s.md"),
    ]
    done = run(*args, "--resume")
    assert done.returncode == 0, done.stderr
    assert [r for r in json.loads(raw.read_text())["results"] if r.get("seed") == 1000] == [failed]
    assert "1000: failed (crashed)" in (tmp_path / "s.md").read_text()
    assert run(*args, "--retry-failed").returncode == 2  # only with --resume


def test_an_evaluation_interval_below_one_step_is_refused(tmp_path):
    """--every -500 used to hang SB3's side (its callback stepped the next evaluation backwards for ever, an
    hour a seed until the timeout); --every 0 evaluated only at the cap (vs_sb3.py) or meant the default
    (tune.py)."""
    for every in ("0", "-500"):
        line = refusal("bench/vs_sb3.py", "--only", "ac", "--seeds", "1000", "--every", every, "--tag", "t")
        assert "--every" in line and every in line
        out = tmp_path / f"tune{every}.json"
        line = refusal(
            "bench/tune.py", "--agent", "actor-critic", "--env", "CartPole-v1", "--seeds", "0",
            "--budget", "5000", "--every", every, "--sb3", "a2c", "--out", str(out),
        )  # fmt: skip
        assert "--every" in line and every in line
        assert not out.exists()


def test_the_tabular_study_says_when_its_budget_was_scaled(tmp_path):
    """A diagnosis at --budget-scale 0.02 trained 1,152 steps on map 0 and printed "budget max(50k, 200 x
    n_states) steps", the presets' own, above its table."""
    args = ["bench/tabular_study.py", "--maps", "tuning", "--n-maps", "1", "--configs", "q-learning"]
    args += ["--workers", "1", "--json", str(tmp_path / "rows.json")]
    scaled = run(*args, "--budget-scale", "0.02")
    assert scaled.returncode == 0, scaled.stderr
    assert json.loads((tmp_path / "rows.json").read_text())[0]["steps"] == 1152  # 0.02 x 200 x 288 states
    assert "budget max(50k, 200 x n_states) steps x 0.02 (--budget-scale)" in scaled.stdout.splitlines()[0]
    plain = run(*args[:-2], "--budget-scale", "1")
    assert "budget max(50k, 200 x n_states) steps;" in plain.stdout.splitlines()[0]


def test_the_tabular_study_refuses_bad_input_with_one_line():
    """--n-maps 0 ended in a traceback (min() of no seeds); an unknown configuration exited 1, not 2."""
    assert "--n-maps" in refusal("bench/tabular_study.py", "--maps", "report", "--n-maps", "0")
    assert "'nope'" in refusal("bench/tabular_study.py", "--maps", "report", "--configs", "nope")
    for option in ("--workers", "--budget-scale"):  # a traceback each (the pool's, learn(0)'s), maps later
        assert option in refusal("bench/tabular_study.py", "--maps", "report", option, "0")


def test_tuning_does_not_rank_a_config_on_the_runs_that_survived():
    """Final returns: config 1 crashed on two seeds of three and used to rank first on its one survivor."""

    def ran(i: int, seed: int, **result: Any) -> dict[str, Any]:
        return {"config_index": i, "overrides": {"lr": i}, "seed": seed, "train_seconds": 1.0, **result}

    runs = [ran(0, s, final_mean=-150.0) for s in range(3)] + [ran(1, 0, final_mean=-120.0)]
    runs += [ran(1, s, error="exit status 1: NaN") for s in (1, 2)]
    ranking = bench_eval(f"__import__('tune').rank({runs!r}, 2, None)")
    assert [e["config_index"] for e in ranking] == [0, 1]
    assert ranking[1]["failed"] == 2


def test_a_results_header_names_the_cpus_vector_extensions():
    """Both kinds of machine the figures come from call themselves "AMD EPYC"; a seed's run differs between
    AVX2 and AVX-512, so the header names the extensions (here, those of this machine's /proc/cpuinfo)."""
    flags = next(
        set(line.partition(":")[2].split())
        for line in Path("/proc/cpuinfo").read_text().splitlines()
        if line.startswith("flags")
    )
    m = bench_eval("__import__('common').machine()")
    assert m["cpu_extensions"] == [
        x for x in ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16") if x in flags
    ]
    line = bench_eval(f"__import__('machine_info').describe({m!r})")
    assert line.startswith(f"{m['nproc']} cores, {m['cpu']} (") and ", ".join(m["cpu_extensions"]) in line


def test_a_suite_resumed_on_another_machine_says_so(tmp_path):
    """A resume kept only the earlier run's date: a table whose SB3 side was measured on an AVX2 machine and
    ours on an AVX-512 one named the second machine alone."""
    raw = tmp_path / "suite.json"
    earlier = {"date": "2026-12-24 01:05 UTC", "nproc": 96, "cpu": "AMD EPYC", "cpu_extensions": ["avx2"]}
    kept = {"row": "td3-mcc", "side": "ours", "seed": 1000, "budget": 1, "episodes": 1, "error": "crashed"}
    raw.write_text(json.dumps({"machine": earlier, "results": [kept]}))
    done = run(
        "bench/suite.py", "--rows", "td3-mcc", "--seeds", "1000", "--sides", "ours", "--steps", "1",
        "--episodes", "1", "--raw", str(raw), "--out", str(tmp_path / "s.md"), "--resume",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    header = (tmp_path / "s.md").read_text().split("\n\n")[1]
    assert "another machine**: 96 cores, AMD EPYC (avx2)" in header
    here = bench_eval("__import__('machine_info').describe(__import__('common').machine())")
    assert f"- Machine: {here};" in header
    assert "resumed a run of 2026-12-24 01:05 UTC" in header


def test_a_count_or_timeout_below_one_is_refused(tmp_path):
    """suite.py --steps 0 ran the rows' own budgets (hours) without saying so; tune.py --budget 0 "tuned" on
    runs of no steps; --episodes 0 failed every measurement one process at a time."""
    suite = ["bench/suite.py", "--rows", "td3-mcc", "--seeds", "1000", "--sides", "ours"]
    suite += ["--raw", str(tmp_path / "s.json"), "--out", str(tmp_path / "s.md")]
    tune = ["bench/tune.py", "--agent", "td3", "--env", "Pendulum-v1", "--seeds", "0", "--threshold", "none"]
    tune += ["--out", str(tmp_path / "t.json")]
    assert "--budget" in refusal(*tune, "--budget", "0")
    assert "--episodes" in refusal(*tune, "--budget", "100", "--episodes", "0")
    assert "--timeout" in refusal(*tune, "--budget", "100", "--timeout", "-1")
    assert "--episodes" in refusal(*suite, "--steps", "1", "--episodes", "0")
    assert "--steps" in refusal(*suite, "--steps", "0")
    assert not any(tmp_path.iterdir())
