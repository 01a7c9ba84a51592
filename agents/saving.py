"""Save folders: atomic replacement, spaces as JSON, and loading that checks before it trusts.

Nothing here reads pickle: arrays go through `np.load(..., allow_pickle=False)`, the rest is JSON.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import json
import os
import shutil
import uuid
import warnings
import zipfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from agents import leftovers, space_json

SAVE_FORMAT = 2
"""Bumped whenever a save's layout changes in a way older code cannot read."""
READABLE_FORMATS = (1, 2)
"""Formats this version loads: 1 is version 0.1's (its agents read both layouts)."""

_AT_FDCWD, _RENAME_EXCHANGE = -100, 2
_libc = None


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one system call (Linux renameat2); False where the system cannot."""
    global _libc
    if _libc is None:
        try:
            _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            _libc.renameat2  # noqa: B018 - probe that the symbol exists
        except (OSError, AttributeError):
            _libc = False
    if not _libc:
        return False
    return _libc.renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def _fsync_tree(root: Path) -> None:
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            _fsync(Path(dirpath, name))
        _fsync(Path(dirpath))


def _fsync(path: Path) -> None:
    """A file or a folder (its entries) on the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder beside `path`; on success swap it into place in one step.

    At every instant `path` holds either the previous complete save or the new one: the new folder is
    written and fsynced first, then exchanged with the old one by `renameat2(RENAME_EXCHANGE)`. Where the
    system lacks that call, the old folder is first renamed to a `.old` sibling that `resolve_save` falls
    back to, so a kill between the two renames still leaves a loadable save. A killed save's temporary
    folder is removed by the next save to `path` (agents/leftovers.py).
    """
    path = Path(path)
    if path.is_symlink():  # save into the folder it names; exchanging the link itself would strand it
        path = path.resolve()
    blocking = file_in_the_way(path)
    if blocking is not None:  # mkdir's word for one above: FileExistsError [Errno 17]
        parent = "its parent " if blocking == path.parent else ""
        what = "it exists and is not" if blocking == path else f"{parent}{blocking} is a file, not"
        raise ValueError(f"cannot save to {path}: {what} a directory")
    check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    leftovers.remove_abandoned(path)  # the copies of earlier saves here that were killed mid-way
    tmp = leftovers.temp_folder(path)
    tmp.mkdir()
    try:
        yield tmp
        _fsync_tree(tmp)
        if path.exists():
            if not _exchange(tmp, path):
                old = _old_sibling(path)
                if old.exists():
                    shutil.rmtree(old)
                os.rename(path, old)
                os.rename(tmp, path)
                _fsync(path.parent)
                shutil.rmtree(old)
                return
            _fsync(path.parent)
        else:
            os.rename(tmp, path)
            _fsync(path.parent)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        leftovers.release(tmp)


def file_in_the_way(path: Path) -> Path | None:
    """The first of `path` and the folders above it that exists and is no folder: what keeps a folder from
    being made there."""
    return next((p for p in (path, *path.parents) if p.exists() and not p.is_dir()), None)


SAVE_FILES = (".json", ".npz", ".keras")
"""What a save folder holds: config.json, numpy arrays and Keras models, and nothing else."""
FOLDER_METADATA = (".DS_Store", "Thumbs.db", "desktop.ini")
"""What a file browser leaves in any folder it shows: replaced with the save, never a user's work."""


def check_replaceable(path: Path) -> None:
    """Refuse to replace a folder that is not a save: the swap would delete whatever else it holds
    (a train.py run folder's metrics and figures, a user's own files, even beside a save)."""
    entries = sorted(path.iterdir()) if path.is_dir() else []
    if not entries:
        return
    own = _save_files(path)
    known = own if own is not None else _save_like(entries)
    strangers = [e.name for e in entries if e.name not in known and e.name not in FOLDER_METADATA]
    if own is None or strangers:
        what = f"holds {strangers[0]!r}, which" if strangers else "holds no save (config.json), and its files"
        if not strangers and (path / "config.json").is_file() and (problem := _config_problem(path)):
            what = f"holds a damaged save ({problem}), whose files"
        hint = " (a run folder's save is its model/ folder)" if (path / "run.json").is_file() else ""
        raise ValueError(
            f"cannot save to {path}: it {what} a save would delete: move them out, or save to an empty or new"
            f" folder{hint}"
        )


def _config_problem(path: Path) -> str | None:
    """Why a damaged save's config.json cannot be read; None for a JSON object (a user's own, maybe)."""
    try:
        read_json(path / "config.json")
    except ValueError as e:
        return str(e)
    return None


def write_config(folder: Path, config: dict[str, Any]) -> None:
    """config.json, last of a save, listing the save's files: what a later save may replace, and no more."""
    files = sorted([*(p.name for p in folder.iterdir()), "config.json"])
    write_json(folder / "config.json", {**config, "files": files})


def _save_files(path: Path) -> set[str] | None:
    """The files of the save at `path`, as its config.json lists them (a save from before the list: its
    .json, .npz and .keras files); None when config.json is missing or is not a save's."""
    try:
        config = json.loads((path / "config.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(config, dict) or not {"class", "format"} <= config.keys():
        return None
    files = config.get("files")
    return {str(name) for name in files} if isinstance(files, list) else _save_like(path.iterdir())


def _save_like(entries: Iterable[Path]) -> set[str]:
    """The names among `entries` of files a save writes: .json, .npz and .keras."""
    return {e.name for e in entries if e.is_file() and e.suffix in SAVE_FILES}


def _old_sibling(path: Path) -> Path:
    return path.parent / f".{path.name}.old"


def resolve_save(path: str | os.PathLike, *, quiet: bool = False) -> Path:
    """The save folder to read at `path`.

    `path` itself; or the `.old` sibling left by a save killed mid-swap; or, for a train.py run folder,
    the newer of its `model/` and `checkpoint/` saves (by step count; a tie goes to `model/`). A damaged one
    of the two is named: in a warning when the other is used (unless `quiet`), else in the error.
    """
    path = Path(path)
    direct = _save_at(path)
    if direct is not None:
        return direct
    if not path.exists():
        raise FileNotFoundError(f"no save at {path}: the folder does not exist")
    if not path.is_dir():
        raise ValueError(f"no save at {path}: it is not a folder")
    found, damaged = [], []
    for name in ("model", "checkpoint"):
        save = _save_at(path / name) or (path / name if (path / name).is_dir() else None)
        if save is not None:  # a folder without config.json is a damaged save: saves write it last
            try:
                found.append((_steps_of(save), name == "model", save))
            except ValueError as e:
                damaged.append(str(e))
    if found:
        steps, _, chosen = max(found)
        for problem in damaged if not quiet else []:
            warnings.warn(f"{problem}; using {chosen} (step {steps}) instead", stacklevel=2)
        return chosen
    best = f" ({path / 'best'} holds a save of its own)" if _save_at(path / "best") else ""  # a run's best/
    if damaged:
        raise ValueError(f"no save at {path} can be read: {'; '.join(damaged)}{best}")
    raise ValueError(
        f"no save at {path}: config.json is missing (nor is there a model/ or checkpoint/ save){best}"
    )


def _steps_of(save: Path) -> int:
    """The step count of a save's config.json; ValueError naming the file when it is unreadable."""
    steps = read_json(save / "config.json").get("num_timesteps")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ValueError(f"{save}/config.json: num_timesteps is not a non-negative integer, got {steps!r}")
    return steps


def has_save_folder(path: Path) -> bool:
    """A folder at `path`, or the `.old` sibling a save killed mid-swap leaves: a save, if maybe damaged."""
    return path.is_dir() or _old_sibling(path).is_dir()


def _save_at(path: Path) -> Path | None:
    if (path / "config.json").is_file():
        return path
    old = _old_sibling(path)
    if not path.exists() and (old / "config.json").is_file():
        return old
    return None


def atomic_write(path: str | os.PathLike, data: str | bytes) -> None:
    """Write a file whole or not at all: a temp sibling, fsynced, then one rename, so a kill (or a power cut
    after the rename) leaves the old file or the new one whole."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        write_synced(tmp, data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_synced(path: Path, data: bytes) -> None:
    """`path.write_bytes(data)`, on the disk before it returns (what a rename over an old file needs)."""
    with path.open("wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def write_json(path: Path, data: dict[str, Any], allow_nan: bool = False) -> None:
    atomic_write(path, json.dumps(data, indent=2, allow_nan=allow_nan) + "\n")


def read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path} is missing") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path} is not valid JSON: {e}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} does not hold a JSON object")
    return data


def load_npz(path: Path, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Every array of an .npz file in memory, read without pickle; ValueError naming the file otherwise."""
    if not path.is_file():
        raise ValueError(f"{path} is missing")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as e:
        raise ValueError(f"{path} is corrupt or not an .npz file ({type(e).__name__}: {e})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise ValueError(f"{path} lacks the array {missing[0]!r}")
    return arrays


def load_episodes(path: Path) -> tuple[list[float], list[int]]:
    """episodes.npz as `episode_returns` and `episode_lengths`: one number per finished episode each, or
    ValueError naming the file (a torn history would load as one, or fail in numpy's words)."""
    arrays = load_npz(path, ("returns", "lengths"))
    returns, lengths = arrays["returns"], arrays["lengths"]
    for name, array in (("returns", returns), ("lengths", lengths)):
        if array.ndim != 1:
            raise ValueError(f"{path}: {name} is not one-dimensional (shape {array.shape})")
    if returns.dtype.kind not in "iuf" or not np.isfinite(returns).all():  # training refuses non-finite
        raise ValueError(f"{path}: returns is not numbers, or not all finite ({returns.dtype})")
    if lengths.dtype.kind not in "iu" or (lengths < 0).any():
        raise ValueError(f"{path}: lengths is not whole numbers of 0 or more ({lengths.dtype})")
    if len(returns) != len(lengths):
        raise ValueError(f"{path}: holds {len(returns)} returns and {len(lengths)} lengths, not one of each")
    return [float(x) for x in returns], [int(x) for x in lengths]


# ---- random-number streams ----------------------------------------------------------------------------


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    return rng.bit_generator.state


def set_rng_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    if state.get("bit_generator") != type(rng.bit_generator).__name__:
        raise ValueError(f"saved random state is for {state.get('bit_generator')!r}")
    rng.bit_generator.state = state


def check_config_fields(folder: Path, config: dict[str, Any]) -> None:
    """Every field `load` uses has its type, so a damaged config.json fails here, naming the field."""

    def bad(name: str, wanted: str) -> ValueError:
        return ValueError(f"{folder}/config.json: {name} is not {wanted}, got {config.get(name)!r}")

    steps = config["num_timesteps"]
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise bad("num_timesteps", "a non-negative integer")
    seed = config.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise bad("seed", "a non-negative integer or null")
    if not isinstance(config["hyperparameters"], dict):
        raise bad("hyperparameters", "an object")
    if not isinstance(config.get("env_kwargs", {}), dict):
        raise bad("env_kwargs", "an object")
    if not isinstance(config.get("env_kwargs_unsaved", []), list):
        raise bad("env_kwargs_unsaved", "a list")
    if not isinstance(config.get("env_id"), (str, type(None))):
        raise bad("env_id", "a string or null")
    if not isinstance(config.get("env_wrappers", []), list):
        raise bad("env_wrappers", "a list")
    for name in ("observation_space", "action_space"):
        problem = space_json.space_json_problem(config[name])
        if problem is not None:
            raise ValueError(f"{folder}/config.json: {name} {problem}")
    for name in ("rng", "predict_rng"):
        try:
            np.random.default_rng().bit_generator.state = config.get(name)
        except (TypeError, ValueError, KeyError):
            raise bad(name, "the state of a numpy PCG64 generator") from None
