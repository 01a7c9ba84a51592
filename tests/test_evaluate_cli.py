"""train.py --evaluate --stochastic (rl-zoo3's enjoy.py flag): sampled actions, seeded, said in the result."""

from __future__ import annotations

import json
from pathlib import Path

from experiment.cli import main

TRAIN = ["--agent", "tabular-actor-critic", "--env", "RobotMaze-v0", "--timesteps", "3000", "--no-progress"]


def _evaluate(capsys, *args: str) -> dict:
    assert main(["--evaluate", *args, "--episodes", "5", "--json"]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_a_stochastic_evaluation_samples_and_repeats_with_its_seed(tmp_path: Path, capsys) -> None:
    assert main([*TRAIN, "--out", str(tmp_path / "run")]) == 0  # a short run: its Gibbs policy is still soft
    capsys.readouterr()
    run = str(tmp_path / "run")
    greedy = _evaluate(capsys, run)
    sampled = _evaluate(capsys, run, "--stochastic", "--seed", "3")
    assert greedy["deterministic"] is True and sampled["deterministic"] is False
    assert len(set(greedy["returns"])) == 1  # one map, one greedy route
    assert sampled["returns"] != greedy["returns"]
    assert _evaluate(capsys, run, "--stochastic", "--seed", "3")["returns"] == sampled["returns"]
    assert _evaluate(capsys, run, "--stochastic", "--seed", "4")["returns"] != sampled["returns"]


def test_stochastic_goes_only_with_evaluate(tmp_path: Path, capsys) -> None:
    assert main([*TRAIN, "--stochastic", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["train.py: error: --stochastic goes only with --evaluate DIR"]
    assert not (tmp_path / "run").exists()


def test_a_run_on_an_env_with_no_time_limit_finishes_its_evaluations(tmp_path: Path, capsys) -> None:
    """CliffWalking-v1 has none: the greedy policy of a short run loops, and train.py hung at its first
    periodic evaluation. Every evaluation now cuts at 10,000 steps and says so."""
    run = ["--agent", "q-learning", "--env", "CliffWalking-v1", "--timesteps", "1000", "--seed", "900"]
    run += ["--eval-every", "500", "--eval-episodes", "1", "--episodes", "2", "--no-progress", "--json"]
    said = "train.py: warning: evaluate: the env has no time limit, and episodes are cut at 10000 steps"
    assert main([*run, "--out", str(tmp_path / "run")]) == 0
    out, err = capsys.readouterr()  # one line a warning, as train.py's errors are
    assert json.loads(out.strip().splitlines()[-1])["returns"] == [-10_000.0] * 2
    assert err.splitlines() and all(line.startswith(said) for line in err.splitlines()), err
    assert main(["--evaluate", str(tmp_path / "run"), "--episodes", "5", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out.strip().splitlines()[-1])["returns"] == [-10_000.0] * 5
    assert len(err.splitlines()) == 1 and err.startswith(said), err


def test_gif_takes_a_gif_name_and_says_so_of_any_other(tmp_path: Path, capsys) -> None:
    """--gif ep.jpg ended in a KeyError traceback (exit 1) from Pillow, after the episode was played; --gif
    ep (no suffix) in "unknown file extension:". A name without a suffix now gets .gif, as a figure's gets
    .png, and another suffix is refused before the save is loaded."""
    from PIL import Image

    assert main([*TRAIN, "--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    run = str(tmp_path / "run")
    for name in ("ep.jpg", "ep.png"):
        assert main(["--evaluate", run, "--episodes", "1", "--gif", str(tmp_path / name)]) == 2
        out, err = capsys.readouterr()
        assert err == f"train.py: error: --gif writes a GIF: {tmp_path / name} should end in .gif\n"
        assert out == "" and not (tmp_path / name).exists()
    assert main(["--evaluate", run, "--episodes", "1", "--gif", str(tmp_path / "ep")]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {tmp_path / 'ep.gif'} (")
    with Image.open(tmp_path / "ep.gif") as image:
        assert image.format == "GIF" and image.n_frames > 1


def test_evaluate_of_a_sweeps_folder_says_so_and_names_a_run(tmp_path: Path, capsys) -> None:
    """--evaluate SWEEP_OUT said 'no save at OUT: config.json is missing', as of a folder of nothing ours."""
    sweep = tmp_path / "sweep"
    assert main([*TRAIN[:4], "--timesteps", "300", "--seeds", "0-1", "--out", str(sweep)]) == 0
    capsys.readouterr()
    assert main(["--evaluate", str(sweep)]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert line == (
        f"train.py: error: {sweep} is a sweep's folder, not a save: evaluate one of its runs "
        f"(e.g. --evaluate {sweep / 'seed_0'})"
    )
    assert main(["--evaluate", str(sweep / "seed_0"), "--episodes", "2"]) == 0
