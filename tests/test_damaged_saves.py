"""A damaged save in a run folder is named: not taken for a missing save or a run never saved, and not
passed over without a word for the other save (an older one).

Found by a user's audit: with model/ and checkpoint/ both damaged (best/ whole), --resume said the run
"stopped before its first save" and to delete the folder, --evaluate that config.json was "missing"; with
model/ alone damaged, --evaluate played checkpoint/ (fewer steps) with no word; a truncated actor.keras was
"File not found".
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from experiment.cli import main

RUN = [
    "--agent",
    "q-learning",
    "--env",
    "RobotMaze-v0",
    "-n",
    "3000",
    "--eval-every",
    "1000",
    "--seed",
    "900",
]
RUN += ["--checkpoint-every", "2000", "--no-progress"]  # checkpoint/ at step 2000, model/ at 3000


@pytest.fixture
def run(tmp_path: Path, capsys) -> Path:
    assert main([*RUN, "--out", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    return tmp_path / "r"


def files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def refused(capsys, *args: str) -> str:
    assert main(list(args)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("train.py: error: "), err
    return err[0]


def test_a_run_whose_saves_are_both_damaged_is_refused_naming_them(run: Path, capsys) -> None:
    for name in ("model", "checkpoint"):
        (run / name / "config.json").write_text("{bad\n")
    before = files(run)
    for args in (["--resume", str(run), "--timesteps", "500"], ["--evaluate", str(run)]):
        line = refused(capsys, *args)
        assert f"no save at {run} can be read: {run}/model/config.json is not valid JSON" in line
        assert f"; {run}/checkpoint/config.json is not valid JSON" in line
        assert f"({run}/best holds a save of its own)" in line
        assert "first save" not in line and "missing" not in line
    assert files(run) == before  # nothing touched: the damaged files are there to mend
    for name in ("model", "checkpoint", "best"):
        shutil.rmtree(run / name)
    line = refused(capsys, "--resume", str(run), "--timesteps", "500")  # the real case keeps its word
    assert f"error: {run} holds a run stopped before its first save: nothing to resume" in line


@pytest.mark.parametrize(
    ("damage", "says", "refusal"),
    [
        ("{bad\n", "config.json is not valid JSON: Expecting", "holds a damaged save (MODEL/config.json is"),
        (None, "config.json is missing", "holds no save (config.json), and its files a save would delete"),
        ('{"num_timesteps": "3000"}', "config.json: num_timesteps is not a non-negative integer, got '3000'",
         "holds no save (config.json), and its files a save would delete"),
    ],
    ids=["not JSON", "missing", "steps not a number"],
)  # fmt: skip
def test_a_damaged_model_save_is_named_when_the_checkpoint_is_played(
    run: Path, capsys, damage: str | None, says: str, refusal: str
) -> None:
    config = run / "model" / "config.json"
    config.unlink() if damage is None else config.write_text(damage)
    warning = (
        re.escape(f"{run}/model/{says}") + ".*" + re.escape(f"; using {run}/checkpoint (step 2000) instead")
    )
    assert main(["--evaluate", str(run), "--episodes", "1", "--json"]) == 0
    out, err = capsys.readouterr()  # the warning in one line, as train.py's errors are
    assert re.fullmatch(f"train.py: warning: {warning}\n", err), err
    assert json.loads(out.strip().splitlines()[-1])["num_timesteps"] == 2000
    before = files(run)
    line = refused(capsys, "--resume", str(run), "--timesteps", "500")  # its files would go with a save
    assert f"cannot save to {run}/model: it " + refusal.replace("MODEL", str(run / "model")) in line
    assert files(run) == before


def test_a_truncated_keras_file_is_named_as_one_not_as_missing(tmp_path: Path, capsys) -> None:
    """Keras' word for a .keras file cut short is "File not found", of a file that is there."""
    run = tmp_path / "ac"
    args = [
        "--agent",
        "actor-critic",
        "--env",
        "CartPole-v1",
        "-n",
        "64",
        "--eval-every",
        "32",
        "--seed",
        "901",
    ]
    args += ["--eval-episodes", "1", "--episodes", "1", "--set", "n_envs=1", "--no-progress"]
    assert main([*args, "--out", str(run)]) == 0
    capsys.readouterr()
    for name in ("model", "checkpoint"):
        actor = run / name / "actor.keras"
        actor.write_bytes(actor.read_bytes()[:1000])
    before = files(run)
    for command in (["--resume", str(run), "--timesteps", "32"], ["--evaluate", str(run)]):
        line = refused(capsys, *command)
        assert line.endswith(
            f"{run}/model/actor.keras is not a .keras archive (a zip file): it is truncated or damaged"
        )
        assert "not found" not in line
    assert files(run) == before
