"""A real two-node Ray cluster on loopback, for tests: `ray start --head` with its own port, temp dir and
token file, and a worker node in a mount namespace of its own (`unshare -m`) where tmpfs mounts hide the
project's folder, /work and /tmp (so the driver's OUT too): a node that shares no disk with the driver and
does not have the project installed, as on a real cluster. The head has no CPUs, so every run goes there.

Everything listens on 127.0.0.1 only. Ray on Linux swaps 127.0.0.1 for the machine's routable address
unless RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0, which in turn makes `ray start --address` refuse to join; the
worker node therefore runs Ray's own `ray start` with that swap turned off for this one process.

Every process is started in a session of its own and stopped by its process-group id: SIGTERM (`--block`
makes `ray start` shut its node down), then SIGKILL for whatever is left. Nothing else on the machine is
touched, other Ray clusters included.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RAY = str(Path(sys.executable).with_name("ray"))
LOOPBACK = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}

# Ray's `ray start`, except that 127.0.0.1 stays 127.0.0.1 (Ray would swap it for the routable address).
WORKER_NODE = """
import sys
import ray._private.services as services
services.resolve_ip_for_localhost = lambda host: host
from ray.scripts.scripts import main
sys.argv[0] = "ray"
main()
"""

# Mounts inside the worker node's namespace, then `ray start` there. $1 token, $2.. folders to hide.
HIDE_AND_START = """
set -e
cd /
token=$(cat "$1"); shift
for dir in "$@"; do if [ -d "$dir" ]; then mount -t tmpfs -o size=16m tmpfs "$dir"; fi; done
mount -t tmpfs -o size=1g tmpfs /tmp
mkdir -p /tmp/node && (umask 077 && printf %s "$token" > /tmp/node/token)
echo "worker node sees: /work [$(ls -A /work 2>/dev/null)] /tmp [$(ls -A /tmp)]"
export RAY_AUTH_TOKEN_PATH=/tmp/node/token
exec "$PYTHON" -c "$LAUNCHER" "${RAY_ARGS[@]}"
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def unshare_problem() -> str | None:
    """Why a hidden worker node cannot be made here, or None when it can."""
    if sys.platform != "linux":
        return "a worker node with hidden folders needs Linux mount namespaces"
    if shutil.which("unshare") is None:
        return "unshare (util-linux) is not installed"
    probe = "mount -t tmpfs tmpfs /mnt && touch /mnt/probe"
    done = subprocess.run(
        ["unshare", "--mount", "--propagation", "private", "sh", "-c", probe], capture_output=True, text=True
    )
    if done.returncode != 0:
        return (
            f"unshare -m with a tmpfs mount is not permitted here: {done.stderr.strip() or done.returncode}"
        )
    return None


@dataclass
class Cluster:
    base: Path
    port: int
    token: Path
    processes: dict[str, subprocess.Popen] = field(default_factory=dict)

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    def driver_env(self, **extra: str) -> dict[str, str]:
        """The environment of a driver on this machine: our token, loopback, our code."""
        env = {**os.environ, **LOOPBACK, "RAY_AUTH_TOKEN_PATH": str(self.token), "PYTHONPATH": str(ROOT)}
        env.pop("RAY_ADDRESS", None)
        return {**env, **extra}

    def log(self, name: str) -> str:
        return (self.base / f"{name}.log").read_text(errors="replace")

    def stop(self) -> list[int]:
        """Stop the worker node, then the head: SIGTERM to each `ray start --block` (it stops its node's
        processes), SIGKILL to whatever of its process group is left. Returns the pids still alive (none)."""
        for name in ("worker", "head"):
            process = self.processes.get(name)
            if process is None:
                continue
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(timeout=20)
            deadline = time.monotonic() + 5
            while _group_members(process.pid) and time.monotonic() < deadline:
                time.sleep(0.1)
            _signal_group(process.pid, signal.SIGKILL)
            if process.poll() is None:
                process.wait(timeout=10)
        deadline = time.monotonic() + 5
        while any(_group_members(p.pid) for p in self.processes.values()) and time.monotonic() < deadline:
            time.sleep(0.1)
        return [pid for p in self.processes.values() for pid in _group_members(p.pid)]


def start(base: Path, worker_cpus: int = 2, hide: tuple[Path, ...] = ()) -> Cluster:
    """Head, then the hidden worker node; returns once the worker node has joined."""
    base.mkdir(parents=True, exist_ok=True)
    token = base / "token"
    token.write_text(secrets.token_hex(32))  # what `ray get-auth-token --generate` writes
    token.chmod(0o600)
    cluster = Cluster(base=base, port=free_port(), token=token)
    env = cluster.driver_env()
    head = [
        RAY, "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={cluster.port}",
        "--num-cpus=0", f"--temp-dir={base / 'head'}", "--include-dashboard=false", "--disable-usage-stats",
        *_own_ports(),
    ]  # fmt: skip
    cluster.processes["head"] = _launch(head, base / "head.log", env)
    try:
        _wait_for(cluster, "head", "Ray runtime started.")
        worker = [
            "start", f"--address={cluster.address}", "--node-ip-address=127.0.0.1", "--block",
            f"--num-cpus={worker_cpus}", "--temp-dir=/tmp/node", "--disable-usage-stats", *_own_ports(),
        ]  # fmt: skip
        hidden = [str(p) for p in dict.fromkeys([ROOT, Path("/work"), *hide])]
        script = f"RAY_ARGS=({' '.join(_quote(a) for a in worker)})\n{HIDE_AND_START}"
        command = ["unshare", "--mount", "--propagation", "private", "bash", "-c", script, "node"]
        node_env = {**env, "PYTHON": sys.executable, "LAUNCHER": WORKER_NODE}
        for name in ("PYTHONPATH", *LOOPBACK):  # a node of a cluster; and nothing of ours on its path
            node_env.pop(name)
        cluster.processes["worker"] = _launch([*command, str(token), *hidden], base / "worker.log", node_env)
        _wait_for(cluster, "worker", "Ray runtime started.")
    except BaseException:
        cluster.stop()
        raise
    return cluster


def drive(cluster: Cluster, jobs: list[dict], timeout: float = 240, **env: str) -> subprocess.Popen:
    """A driver process, as train.py would be: run_many on the cluster; prints the results as JSON."""
    code = (
        "import json, sys\n"
        "from experiment.backends import Job, run_many\n"
        "jobs = [Job(**j) for j in json.loads(sys.argv[1])]\n"
        "results = run_many(jobs, backend='ray', ray_address=sys.argv[2])\n"
        "print(json.dumps(results))\n"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code, json.dumps(jobs), cluster.address],
        cwd=tempfile.gettempdir(),
        env=cluster.driver_env(**env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def runner_pids(root: int, busy: bool = True) -> list[int]:
    """Runner actors under process `root` (busy: only those running a job), found by their process titles."""
    title = "ray::Runner.run" if busy else "ray::Runner"
    return [pid for pid in descendants(root) if cmdline(pid).startswith(title)]


# ---- processes, read from /proc (no psutil needed) ---------------------------------------------------------


def _stat(pid: int | str) -> list[str] | None:
    """/proc/PID/stat's fields after the command name: state, ppid, pgid, ..."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _processes() -> list[tuple[int, list[str]]]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (fields := _stat(entry.name)) is not None:
            found.append((int(entry.name), fields))
    return found


def descendants(root: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for pid, fields in _processes():
        children.setdefault(int(fields[1]), []).append(pid)
    found, todo = [], [root]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def listening_addresses(pids: list[int]) -> set[str]:
    """The IP addresses that these processes' TCP servers listen on."""
    inodes = set()
    for pid in pids:
        try:
            links = [os.readlink(fd) for fd in Path(f"/proc/{pid}/fd").iterdir()]
        except OSError:
            continue
        inodes.update(link[8:-1] for link in links if link.startswith("socket:["))
    found = set()
    for table, family in (("tcp", socket.AF_INET), ("tcp6", socket.AF_INET6)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                raw = bytes.fromhex(fields[1].split(":")[0])
                raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))  # host-order words
                found.add(socket.inet_ntop(family, raw))
    return found


def _own_ports() -> list[str]:
    """Ports with fixed defaults, chosen free so that two clusters (two pytest workers) never collide."""
    flags = ["--dashboard-agent-listen-port", "--dashboard-agent-grpc-port", "--metrics-export-port",
             "--runtime-env-agent-port", "--ray-client-server-port"]  # fmt: skip
    return [f"{flag}={free_port()}" for flag in flags]


def _launch(command: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen:
    with open(log, "w") as out:
        return subprocess.Popen(
            command, stdout=out, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )


def _wait_for(cluster: Cluster, name: str, line: str, timeout: float = 90) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if line in cluster.log(name):
            return
        if cluster.processes[name].poll() is not None:
            break
        time.sleep(0.2)
    raise RuntimeError(f"the {name} node did not start:\n{cluster.log(name)[-3000:]}")


def _quote(text: str) -> str:
    return "'" + text.replace("'", "'\\''") + "'"


def _signal_group(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pgid, sig)


def _group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes of a process group."""
    return [pid for pid, fields in _processes() if int(fields[2]) == pgid and fields[0] != "Z"]
