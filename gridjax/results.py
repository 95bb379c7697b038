"""A sweep's results directory (DESIGN §2), written atomically and read back.

- ``config.json``: the config as given and its resolved points;
- ``chunks/*.npz``: the finished pieces of a running sweep (what a resumed run keeps);
- ``steps.npz``: ``steps[point, trial, episode]``, ``optimal[point, trial]`` and each
  point's swept values;
- ``summary.csv``: one row per point, its values and Table 6.1's measures with 95 % CIs;
- ``manifest.json``: versions, seed, wall and compile seconds, agent-steps per second;
- ``plots/*.png``;
- ``.lock``: while a sweep runs into it, the host and pid of its driver (see :class:`Lock`).

Every file is written to a temporary name and renamed, so a crash never leaves a file that
looks complete but is not.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import errno
import fcntl
import io
import json
import os
import socket
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from gridjax import metrics

__all__ = ["CHUNK_FIELDS", "LOCK", "Lock", "SUMMARY_COLUMNS", "Results", "load",
           "load_arrays", "load_chunk", "present", "save_arrays", "summary_rows", "versions",
           "write_atomic", "write_json", "write_summary"]

SUMMARY_COLUMNS = ("average_time", "best_performance", "episodes_to_best",
                   "trial_best_performance", "trial_episodes_to_best", "optimal_distance",
                   "capped_share")


def write_atomic(path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory, removed
    if the write fails; an error writing it (a full disk) names ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = None
    try:
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        with os.fdopen(handle, "wb") as file:
            file.write(data.encode() if isinstance(data, str) else data)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException as error:
        if temporary is not None:
            with contextlib.suppress(FileNotFoundError):  # its directory may have vanished
                os.unlink(temporary)
        if isinstance(error, OSError):
            error.filename = str(path)
        raise


def present(directory) -> None:
    """Raise ``FileNotFoundError`` where ``directory`` is no longer a results directory (it
    vanished while a sweep ran: writing on would make one that is not)."""
    if not (Path(directory) / "config.json").is_file():
        raise FileNotFoundError(errno.ENOENT, "the results directory vanished", str(directory))


LOCK = ".lock"


class Lock:
    """A results directory's lock, held by the process writing into it, so that a second
    one refuses at once (``ValueError``, naming the holder's host and pid): two sweeps
    writing into one directory would each redo the other's chunks. It is the kernel's
    (``flock``) on ``directory/.lock``, which ends with its holder however that ends: a
    lock file left by a killed process holds nothing. The file names its holder, for the
    message; it is removed on :meth:`release`."""

    def __init__(self, directory):
        self.directory, self.path, self._handle = Path(directory), Path(directory) / LOCK, None

    def acquire(self) -> Lock:
        while self._handle is None:
            handle = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(handle, 4096).decode(errors="replace").strip()
                os.close(handle)
                raise ValueError(f"results: {self.directory} is being written by another "
                                 f"sweep ({holder or 'a process'}); wait for it to end, or "
                                 f"choose another --out") from None
            except BaseException:
                os.close(handle)
                raise
            try:  # not a file its last holder removed meanwhile
                current = os.stat(self.path).st_ino == os.fstat(handle).st_ino
            except FileNotFoundError:
                current = False
            if not current:
                os.close(handle)
                continue
            self._handle = handle
            os.ftruncate(handle, 0)
            os.write(handle, f"pid {os.getpid()} on {socket.gethostname()}\n".encode())
        return self

    def release(self) -> None:
        if self._handle is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            os.close(self._handle)
            self._handle = None

    __enter__ = acquire

    def __exit__(self, *exc) -> None:
        self.release()


def save_arrays(path, **arrays) -> None:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    write_atomic(path, buffer.getvalue())


def load_arrays(path) -> dict:
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


CHUNK_FIELDS = ("point", "trial", "steps", "optimal", "useful_steps", "lane_steps", "seconds")


def load_chunk(path, jobs: list[tuple[int, int]], episodes: int) -> dict | None:
    """What the chunk file ``path`` holds for ``jobs`` ((point, trial) pairs) of
    ``episodes`` episodes, or ``None`` where there is none or it cannot be read whole: a
    truncated or damaged file is run again, never trusted. A file of other jobs (a sweep
    cut into chunks another way) is an error."""
    path = Path(path)
    try:
        saved = load_arrays(path)
        whole = (set(saved) >= set(CHUNK_FIELDS)
                 and saved["steps"].shape == (len(saved["trial"]), episodes)
                 and saved["point"].shape == saved["trial"].shape == saved["optimal"].shape)
    except FileNotFoundError:
        return None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        whole = False
    if not whole:
        return None
    if list(zip(saved["point"].tolist(), saved["trial"].tolist())) != jobs:
        raise ValueError(f"results: {path} belongs to another sweep; remove "
                         f"{path.parents[1]} or choose another --out")
    return saved


def versions() -> dict:
    """What a manifest records of the software and machine that made it."""
    import platform

    import jax

    from gridjax.version import __version__

    return {"gridjax": __version__, "jax": jax.__version__, "numpy": np.__version__,
            "python": platform.python_version(),
            "machine": f"{platform.machine()}, {jax.devices()[0].device_kind}"}


def write_json(path, value) -> None:
    write_atomic(path, json.dumps(value, indent=2, sort_keys=True) + "\n")


def summary_rows(points: list[dict], steps: np.ndarray, optimal: np.ndarray,
                 caps: list[int]) -> list[dict]:
    """One row per point: its index, group, label, swept values, and the measures of
    :func:`metrics.summarise` (``caps``: each point's step count of a capped episode)."""
    rows = []
    for point, point_steps, point_optimal, cap in zip(points, steps, optimal, caps):
        s = metrics.summarise(point_steps, point_optimal, cap=cap)
        row = {"point": point["index"], "group": point["group"], "label": point["label"]}
        row.update(point["values"])
        row.update({key: s[key] for key in SUMMARY_COLUMNS if key in s})
        row["average_time_ci_low"], row["average_time_ci_high"] = s["average_time_ci"]
        row["trials"], row["episodes"] = s["trials"], s["episodes"]
        rows.append(row)
    return rows


def write_summary(path, rows: list[dict]) -> None:
    columns = list(dict.fromkeys(key for row in rows for key in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({key: _cell(row.get(key, "")) for key in columns})
    write_atomic(path, buffer.getvalue())


def _cell(value):
    return f"{value:.6g}" if isinstance(value, float) else value


@dataclasses.dataclass(frozen=True)
class Results:
    """A finished sweep read back: ``steps[point, trial, episode]``, ``optimal[point,
    trial]``, ``points`` (index, group, label, swept values), ``summary`` (rows of
    summary.csv as dicts of strings), ``config`` and ``manifest``."""
    directory: Path
    steps: np.ndarray
    optimal: np.ndarray
    points: list
    summary: list
    config: dict
    manifest: dict


def load(directory) -> Results:
    """Read a results directory written by :func:`gridjax.sweep.run`."""
    directory = Path(directory)
    if not (directory / "manifest.json").exists():
        state = "unfinished (run the sweep again to finish it)" if (
            directory / "config.json").exists() else "not a results directory"
        raise ValueError(f"results: {directory} is {state}")
    arrays = load_arrays(directory / "steps.npz")
    with open(directory / "summary.csv", newline="") as file:
        summary = list(csv.DictReader(file))
    config = json.loads((directory / "config.json").read_text())
    return Results(directory, arrays["steps"], arrays["optimal"], config["points"], summary,
                   config, json.loads((directory / "manifest.json").read_text()))
