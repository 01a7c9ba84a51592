"""Many runs at once: seeds times a hyperparameter grid, each an ordinary run, then statistics that do not
flatter (experiment/stats.py: IQM with a bootstrap 95% CI beside mean and median).

A sweep folder holds sweep.json (the plan, written first), a run folder per run (OUT/seed_<s>/ or
OUT/<key>=<value>/seed_<s>/, each with result.json written last, atomically, once the run is over, then
given the attempts the run took by the driver), summary.json and learning_curves.png. `resume_sweep(OUT)`
keeps every run whose result.json is there and redoes the rest from scratch, so a sweep killed half-way
ends with the summary an undisturbed one writes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agents import saving
from experiment import figures, folder_lock
from experiment.backends import run_many
from experiment.inputs import (
    BAD_INPUT,
    NeverUpdates,
    check_env_id,
    check_map_files,
    json_or_text,
    map_files,
    planned_learning_starts,
    positive_count,
    refuse_changed_meaning,
    split_sets,
    typed,
    warn_if_never_updated,
)
from experiment.jobs import Job, clear_unfinished, is_finished, read_result, write_result
from experiment.quiet import quiet_agent_class
from experiment.runs import RunSpec, check_empty, check_new_out, check_spec, default_out, run_job
from experiment.sweep_summary import summarise, table

# ---- what to run ----------------------------------------------------------------------------------------

PLAN_VERSION = 2
"""sweep.json's format: 2 since 2026-12-25 (map files recorded, empty grid items refused); 1 has no key."""


def split_values(text: str, strict: bool = True) -> list[str]:
    """'1e-3,[64,64],true' -> ['1e-3', '[64,64]', 'true']: commas inside brackets do not split. `strict`
    refuses an empty item (a plan from before 2026-12-25 dropped them, and resumes so)."""
    parts, depth, current = [], 0, ""
    for ch in text:
        depth += {"[": 1, "{": 1, "]": -1, "}": -1}.get(ch, 0)
        if depth < 0:
            break
        if ch == "," and depth == 0:
            parts, current = [*parts, current], ""
        else:
            current += ch
    if depth != 0:
        raise ValueError(f"--grid values {text!r}: unbalanced brackets")
    values = [p.strip() for p in [*parts, current]]
    if strict and len(values) > 1 and not all(values):  # "0.1,,0.2" or "0.1,": as --seeds refuses
        raise ValueError(f"--grid values {text!r} have an empty item between commas")
    return [v for v in values if v]


def parse_grid(items: Sequence[str], strict: bool = True) -> list[dict[str, str]]:
    """["lr=0.1,0.5", "hidden=[64,64],[32]"] -> the product, one dict of KEY -> value text per grid point."""
    axes: list[tuple[str, list[str]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        options = split_values(values, strict)
        if not sep or not key.strip() or not options:
            raise ValueError(f"--grid {item!r}: use KEY=V1,V2,...")
        if key.strip() in dict(axes):
            raise ValueError(f"--grid names {key.strip()!r} twice")
        meant = [json_or_text(v) for v in options] if strict else options  # 0.9 and 0.90 are one point
        repeated = next((v for i, v in enumerate(options) if meant[i] in meant[:i]), None)
        if repeated is not None:  # two points would share one folder per seed
            raise ValueError(f"--grid {key.strip()} lists {repeated} twice")
        axes.append((key.strip(), options))
    return [
        dict(zip([k for k, _ in axes], combo, strict=True))
        for combo in itertools.product(*[v for _, v in axes])
    ]


def point_name(point: dict[str, str]) -> str:
    """A grid point as typed: "lr=0.1,gamma=0.9" (empty for the no-grid case)."""
    return ",".join(f"{k}={v}" for k, v in point.items())


def point_folder(name: str) -> str:
    """The one folder of a grid point: a map's path (desc_file=maps/a.map) would nest folders, so its "/"
    is written %2F, and "%" itself %25 so that no two names share a folder. A name past 200 bytes (a file
    name holds 255) keeps its first 180 and a digest of the whole."""
    folder = name.replace("%", "%25").replace("/", "%2F")
    if len(folder.encode()) <= 200:
        return folder
    digest = hashlib.sha256(name.encode()).hexdigest()[:16]
    return folder.encode()[:180].decode(errors="ignore") + "~" + digest


def used_values(point: dict[str, str], spec: RunSpec) -> dict[str, Any]:
    """A grid point as its runs use it, parsed as `--set` parses it (0.1, not "0.1"), so summary.json can
    be read without guessing types. desc_file stays the map's path: the rows read from it say less."""
    used: dict[str, Any] = {}
    for key, text in point.items():
        if key == "desc_file":
            used[key] = text
        else:
            used[key] = spec.env_kwargs[key[4:]] if key.startswith("env.") else spec.hyperparameters[key]
    return used


def plan_points(plan: dict[str, Any]) -> list[tuple[str, dict[str, Any], RunSpec]]:
    """Every grid point of a sweep plan: its name (the text typed, which names its folder), its values as
    its runs use them, and its RunSpec (seed aside).

    Bad values are refused here, before any run starts, not in one worker after the others have run.
    """
    check_map_files(plan.get("map_files", {}))  # a resume reads the map files again
    older = plan.get("version", 1) < PLAN_VERSION
    points = []
    for point in parse_grid(plan["grid"], strict=not older):
        hyper, env_kwargs = split_sets([*plan["sets"], *(f"{k}={v}" for k, v in point.items())])
        spec = RunSpec(plan["agent"], plan["env"], env_kwargs, typed(plan["agent"], hyper), **plan["options"])
        if older:
            refuse_changed_meaning(spec.agent, spec.env, spec.hyperparameters)
        check_spec(spec)
        points.append((point_name(point), used_values(point, spec), spec))
    return points


def plan_runs(plan: dict[str, Any]) -> list[dict[str, Any]]:
    """Every run of a sweep plan: its seed, grid point, point name, folder (relative to OUT), RunSpec JSON."""
    runs = []
    for name, point, spec in plan_points(plan):
        for seed in plan["seeds"]:
            folder = Path(point_folder(name)) / f"seed_{seed}" if name else Path(f"seed_{seed}")
            runs.append(
                {
                    "seed": seed,
                    "point": point,
                    "name": name,
                    "folder": str(folder),
                    "spec": {**dataclasses.asdict(spec), "seed": seed},
                }
            )
    return runs


# ---- running it -----------------------------------------------------------------------------------------


def run_sweep(
    agent: str,
    env: str,
    *,
    seeds: list[int],
    grid: list[str],
    out: str | Path | None = None,
    sets: list[str] | None = None,
    verbose: bool = True,
    **options: Any,
) -> dict[str, Any]:
    """Plan a sweep into OUT/sweep.json, then run it. `options` are RunSpec fields and the backend's
    (backend, workers, retries, ray_address)."""
    check_env_id(env)
    highest = quiet_agent_class(agent).max_seed  # refused before any run, not in every run
    if max(seeds) >= highest:
        raise ValueError(f"--seeds: {agent} takes seeds below {highest} (Keras's limit), got {max(seeds)}")
    backend = {k: options.pop(k) for k in ("backend", "workers", "retries", "ray_address") if k in options}
    plan = {
        "agent": agent,
        "env": env,
        "seeds": seeds,
        "grid": list(grid),
        "sets": list(sets or []),
        "options": options,
    }
    keys = [{item.partition("=")[0].strip() for item in plan[name]} for name in ("sets", "grid")]
    both = sorted(keys[0] & keys[1])  # the grid's values would win without a word (old plans resume so)
    if both:
        raise ValueError(f"--set {both[0]} and --grid {both[0]}: give one of them")
    plan["map_files"] = map_files(
        plan["sets"], [p["desc_file"] for p in parse_grid(grid) if "desc_file" in p]
    )
    plan["version"] = PLAN_VERSION
    plan_runs(plan)
    out = Path(out) if out is not None else default_out(env, agent, "sweep")
    check_new_out(out)
    created = not out.exists()
    with folder_lock.holding(out):
        check_empty(out)
        saving.write_json(out / "sweep.json", plan)
        try:
            return _run_planned(out, verbose=verbose, **backend)
        except BAD_INPUT:  # refused before any run (--workers, a Ray address, a token): no half-made OUT
            if [p.name for p in folder_lock.entries(out)] == ["sweep.json"]:
                (out / "sweep.json").unlink()
                if created:
                    (out / folder_lock.LOCK_FILE).unlink()
                    out.rmdir()
            raise


def is_sweep(folder: str | Path) -> bool:
    return (Path(folder) / "sweep.json").is_file()


def resume_sweep(
    out: str | Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    retries: int = 2,
    ray_address: str | None = None,
    verbose: bool = True,
) -> dict[str, Any]:
    """Run every planned run of OUT that has no result.json yet (from scratch), then write the summary."""
    saving.read_json(Path(out) / "sweep.json")  # no sweep there: said before the lock would make a folder
    with folder_lock.holding(Path(out)):
        options = dict(backend=backend, workers=workers, retries=retries, ray_address=ray_address)
        return _run_planned(Path(out), verbose=verbose, **options)


def _run_planned(out: Path, *, verbose: bool = True, **backend_options: Any) -> dict[str, Any]:
    """resume_sweep's work, with OUT's lock already held (by it, or by run_sweep)."""
    workers, backend = backend_options.get("workers"), backend_options.get("backend", "local")
    plan = saving.read_json(out / "sweep.json")
    runs = plan_runs(plan)
    if workers is not None:
        positive_count("--workers", workers)
    todo = []
    for i, run in enumerate(runs):
        legacy = out / run["name"] / f"seed_{run['seed']}"  # a map's run, in a sweep before point_folder
        if "/" in run["name"] and not is_finished(out / run["folder"]) and is_finished(legacy):
            run["folder"] = str(legacy.relative_to(out))
        run["out"] = str(out / run["folder"])
        finished = read_result(run["out"])
        if finished is not None:  # kept, with the attempts it took (record() wrote them into result.json)
            run.update(ok=True, **finished)
            run.setdefault("attempts", 1)  # its driver died before record(), or an older sweep: the last one
            continue
        folder_lock.refuse_if_held(Path(run["out"]))  # a partial run another process still writes is not ours
        clear_unfinished(run["out"])  # a partial run is redone from scratch
        todo.append(i)
    if len(todo) < len(runs):  # on stderr like the progress lines, --json or not
        print(f"{len(runs) - len(todo)} of {len(runs)} runs already finished in {out}", file=sys.stderr)

    def record(k: int, result: dict[str, Any]) -> None:
        run = runs[todo[k]]
        run.update({k: v for k, v in result.items() if k != "out"})
        kept = read_result(run["out"]) if result["ok"] else None
        if kept is not None:  # a --resume then counts the attempts this run took, as this summary does
            write_result(run["out"], {**kept, "attempts": result["attempts"]})
        what = f"seed {run['seed']}" + (f" {run['name']}" if run["name"] else "")
        said = f"mean return {result['mean_return']:.2f}" if result["ok"] else f"FAILED: {result['error']}"
        done = sum("ok" in r for r in runs)
        print(f"[{done}/{len(runs)}] {what}: {said}", file=sys.stderr)

    jobs = [
        Job("experiment.sweep:sweep_job", {"spec": runs[i]["spec"]}, str(out / runs[i]["folder"]))
        for i in todo
    ]
    run_many(jobs, **backend_options, on_done=record)
    for _, _, spec in plan_points(plan):  # said once, of the first grid point whose runs never update
        starts = planned_learning_starts(spec.agent, spec.env, spec.hyperparameters)
        if spec.timesteps is not None and warn_if_never_updated(starts, spec.timesteps, "its runs end"):
            break
    points = list({r["name"]: r["point"] for r in runs}.items())  # in plan order; not re-checked
    summary = {**summarise(runs, points), "out": str(out), "backend": backend}
    summary["failed"] = sum(not r["ok"] for r in runs)
    saving.write_json(out / "summary.json", summary)
    groups = {
        name: [out / r["folder"] / "metrics.csv" for r in runs if r["ok"] and r["name"] == name]
        for name, _ in points
    }
    title = f"{plan['agent']} on {plan['env']}, {len(plan['seeds'])} seeds"
    figures.sweep_curves(groups, out / "learning_curves.png", title=title)
    if verbose:
        print(table(summary))
        print(f"summary: {out / 'summary.json'}")
    return summary


def sweep_job(spec: dict[str, Any], out: str) -> dict[str, Any]:
    """One run of a sweep in a worker: the run, then its result.json, written last and atomically. A run
    that never updates is said once by the driver, not by every worker in Python's two-line form."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NeverUpdates)
        result = run_job(spec, out)
    names = ("mean_return", "std_return", "num_timesteps", "train_seconds", "returns", "exact", "solved")
    kept = {k: result[k] for k in names}
    write_result(out, kept)
    return kept
