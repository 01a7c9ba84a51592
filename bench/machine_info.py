"""Where and with what a benchmark's numbers were taken: the header of every table (common.machine).

The CPU's model name alone does not tell the machines apart: both kinds of "AMD EPYC" this project ran on
say so, and a seed's run differs between them (AVX-512 and AVX2 round differently), so the vector
extensions that change the arithmetic are recorded too.
"""

from __future__ import annotations

import os
import platform
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

EXTENSIONS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16")
"""The /proc/cpuinfo flags, of those that TensorFlow's and torch's kernels pick by, that a header names."""


def package_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def machine() -> dict[str, Any]:
    """What a results header says about where and with what the numbers were taken."""
    cpu, flags = "unknown", None
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and cpu == "unknown":
                cpu = value.strip()
            elif key.strip() == "flags" and flags is None:
                flags = set(value.split())
    packages = ("tensorflow", "keras", "torch", "stable-baselines3", "gymnasium", "numpy")
    return {
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "nproc": os.cpu_count(),
        "cpu": cpu,
        "cpu_extensions": None if flags is None else [x for x in EXTENSIONS if x in flags],
        "os": platform.platform(),
        "python": platform.python_version(),
        **{pkg: package_version(pkg) for pkg in packages},
        "load_average_at_start": os.getloadavg() if hasattr(os, "getloadavg") else None,
    }


def describe(m: dict[str, Any]) -> str:
    """'2 cores, AMD EPYC (avx2, fma, avx512f, avx512_bf16)'; a raw file from before the extensions were
    recorded gives the model name alone."""
    extensions = m.get("cpu_extensions")
    shown = "" if extensions is None else f" ({', '.join(extensions) or 'no AVX2'})"
    return f"{m['nproc']} cores, {m['cpu']}{shown}"


def same_machine(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Cores, model name and (where both recorded them) vector extensions alike; True where `a` records no
    machine at all (nothing to tell them apart by)."""
    if "cpu" not in a:
        return True
    recorded = a.get("cpu_extensions") is not None and b.get("cpu_extensions") is not None
    return (a["nproc"], a["cpu"]) == (b["nproc"], b["cpu"]) and (
        not recorded or a["cpu_extensions"] == b["cpu_extensions"]
    )
