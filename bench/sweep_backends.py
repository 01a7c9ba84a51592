"""The same sweep on each backend: wall seconds of N runs on the local pool, on a Ray started in-process,
and on a `ray start` cluster, and whether every backend gave the same results.

    python bench/sweep_backends.py [--agent actor-critic] [--env CartPole-v1] [--timesteps 5000]
                                   [--runs 6] [--workers 2] [--ray-address HOST:PORT]

Each backend's sweep runs in a fresh driver process, one after the other, timed from before `run_many` to
its return: pool or Ray start-up, worker start-up (the TensorFlow import once per worker), the runs, and
bringing the run folders back. The overhead per run is (backend seconds - local seconds) / runs.
With --ray-address the cluster's token must be where Ray looks (RAY_AUTH_TOKEN_PATH or ~/.ray/auth_token).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import common

SCRIPT = Path(__file__).resolve()
IGNORED = ("train_seconds", "attempts", "out")


def sweep(
    backend: str, agent: str, env: str, timesteps: int, runs: int, workers: int, address: str | None
) -> dict[str, Any]:
    from experiment.backends import Job, run_many

    with tempfile.TemporaryDirectory() as out:
        jobs = [
            Job(
                "experiment.jobs:train_job",
                {"agent": agent, "env": env, "seed": seed, "timesteps": timesteps},
                out=f"{out}/seed_{seed}",
            )
            for seed in range(runs)
        ]
        start = time.perf_counter()
        results = run_many(jobs, backend=backend, workers=workers, ray_address=address)
        seconds = time.perf_counter() - start
        folders = sum(Path(job.out, "result.json").is_file() for job in jobs)
    return {
        "seconds": seconds,
        "folders_back": folders,
        "train_seconds": [r.get("train_seconds") for r in results],
        "results": [{k: v for k, v in r.items() if k not in IGNORED} for r in results],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agent", default="actor-critic")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--timesteps", type=int, default=5000)
    parser.add_argument("--runs", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--ray-address", default=None)
    args = parser.parse_args()
    backends = [("local pool", "local", None), ("ray in-process", "ray", None)]
    if args.ray_address:
        backends.append((f"ray cluster {args.ray_address}", "ray", args.ray_address))
    rows, measured = [], []
    for name, backend, address in backends:
        common.log(f"{name}: {args.runs} runs of {args.agent} on {args.env}, {args.timesteps} steps each")
        task = {"task": "sweep", "backend": backend, "address": address, **vars(args)}
        task["threads"] = 1
        result = common.run_worker(SCRIPT, task, timeout=3600)
        if "error" in result:
            sys.exit(f"{name}: {result['error']}")
        measured.append((name, result))
    local = measured[0][1]
    for name, result in measured:
        same = result["results"] == local["results"]
        overhead = (result["seconds"] - local["seconds"]) / args.runs
        rows.append(
            [
                name,
                f"{result['seconds']:.1f}",
                f"{result['seconds'] / args.runs:.2f}",
                "-" if result is local else f"{overhead:+.2f}",
                f"{result['folders_back']}/{args.runs}",
                "yes" if same else "NO",
            ]
        )
    headers = ["backend", "sweep s", "s/run", "overhead s/run vs local", "folders under OUT", "same results"]
    print(common.md_table(headers, rows))
    ok = [r["ok"] for r in local["results"]]
    means = [r.get("mean_return") for r in local["results"]]
    print(f"runs ok: {sum(ok)}/{len(ok)}; mean returns (local, seeds 0-{args.runs - 1}): {means}")
    print(json.dumps({"machine": common.machine()}))


if __name__ == "__main__":
    if "--worker" in sys.argv:
        sys.path.insert(0, str(SCRIPT.parents[1]))
        common.worker_main({"sweep": sweep})
    else:
        main()
