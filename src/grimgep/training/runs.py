"""Run folders: config, per-epoch metrics CSV, atomic checkpoints, one writer, no silent overwrite.

A run folder holds ``config.json``, ``metrics.csv`` (one row per epoch), ``checkpoint.pt`` and
the one before it, ``checkpoint.prev.pt``, ``clusters.jsonl`` (GRIMGEP runs), ``DONE`` once
finished, and ``run.lock``: the training process holds an OS lock on it (``fcntl.flock``),
released however that process ends, so a second writer is refused with the holder's pid.
Every damaged or missing file is reported as a :class:`RunFileError` that names the file,
what is wrong with it and what the user can do.
"""

from __future__ import annotations

import csv
import errno
import fcntl
import io
import json
import lzma
import math
import os
import pathlib
import pickle
import re
import shutil
import time
from typing import Any

import numpy as np

from grimgep.grim.records import ClusterRecord
from grimgep.training import columns

CONFIG = "config.json"
METRICS = "metrics.csv"
CHECKPOINT = "checkpoint.pt"
PREV_CHECKPOINT = "checkpoint.prev.pt"
CLUSTERS = "clusters.jsonl"
DONE = "DONE"
LOCK = "run.lock"
#: What every checkpoint holds (:meth:`grimgep.training.loop.Trainer.state_dict`).
CHECKPOINT_KEYS = ("epoch", "env_steps", "wall_time", "rng", "vae", "sac", "buffer", "sampler", "sampler_gen")


class RunExistsError(FileExistsError):
    pass


class RunFileError(ValueError):
    """A file of a run folder is missing, empty, truncated, unparseable or of the wrong schema."""

    def __init__(self, path: pathlib.Path, problem: str, remedy: str):
        self.path, self.problem, self.remedy = path, problem, remedy
        super().__init__(f"{path}: {problem}; {remedy}")


class PickledCheckpointError(RunFileError):
    """A checkpoint holding pickled objects (grimgep before 0.2): never loaded, upgradable."""


class RunNotFoundError(FileNotFoundError):
    """``--resume`` of a folder that does not exist or is empty."""


#: errno values of a write that found no room: the disk is full, or the user's quota is spent.
NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


class DiskFullError(OSError):
    """A run file could not be written for want of space. The write was undone (no partial row,
    line or checkpoint is left), the last good checkpoint is intact, and the message says what to
    free and how to resume."""

    def __init__(self, path: pathlib.Path, cause: OSError):
        run_dir = path.parent
        try:
            free = shutil.disk_usage(run_dir).free
        except OSError:
            free = -1
        ckpt = run_dir / CHECKPOINT
        size = ckpt.stat().st_size if ckpt.exists() else 0
        need = f"; a checkpoint of this run takes {size / 1e6:.0f} MB, written beside the last one" if size else ""
        self.path, self.run_dir = path, run_dir
        super().__init__(
            cause.errno,
            f"{run_dir}: no space left on its disk while writing {path.name} ({cause.strerror or cause}); "
            f"{free / 1e6:.0f} MB free there{need}. The write was undone and the last checkpoint is intact: "
            "free space on that file system (other runs' checkpoint.prev.pt files are the largest safe to "
            "delete), then run the same command with --resume (a sweep: the same command)",
        )

    def __str__(self) -> str:
        return self.strerror  # the message alone, without OSError's "[Errno 28]" prefix


def no_space(e: BaseException) -> bool:
    """Whether ``e`` is a write that found no room (ENOSPC, EDQUOT)."""
    return isinstance(e, OSError) and e.errno in NO_SPACE


class RunLockedError(RuntimeError):
    """Another live process holds a run (or sweep) folder's lock."""

    def __init__(self, lock_path: pathlib.Path, pid: int | None):
        self.lock_path, self.pid = lock_path, pid
        who = f"process {pid}" if pid else "another process"
        super().__init__(
            f"{lock_path.parent} is in use by {who} (it holds {lock_path}); "
            "wait for it to finish or stop it, then run the command again"
        )


def is_empty_run_dir(path: pathlib.Path) -> bool:
    """True when ``path`` does not exist or holds nothing but a stale lock file."""
    return not path.exists() or all(p.name == LOCK for p in path.iterdir())


class RunLock:
    """An exclusive ``flock`` on ``<folder>/<name>`` (default ``run.lock``) holding the owner's pid.

    The OS releases it when the process ends, however it ends (SIGKILL included). ``wait``:
    seconds to keep trying while another process holds it (a killed sweep's worker exiting).
    """

    def __init__(self, folder: pathlib.Path, wait: float = 0.0, name: str = LOCK):
        self.path = pathlib.Path(folder) / name
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                if time.monotonic() >= deadline:
                    pid = self.holder()
                    os.close(self.fd)
                    raise RunLockedError(self.path, pid) from None
                time.sleep(0.2)
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())

    def holder(self) -> int | None:
        try:
            return int(self.path.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            return None

    def release(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)  # closing the descriptor releases the flock
            self.fd = -1

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def refuse_existing(paths: list[pathlib.Path], overwrite: bool) -> None:
    """Raise ``FileExistsError`` for the first of ``paths`` that exists, unless ``overwrite``."""
    clash = [p for p in paths if p.exists()]
    if clash and not overwrite:
        raise FileExistsError(f"{clash[0]} exists; pass --overwrite to replace it, or choose another --out")


def append_whole(path: pathlib.Path, text: str) -> None:
    """Append ``text`` to ``path`` whole or not at all: a write that fails part-way (a full disk)
    is cut back to the file's size before it, then raised (:class:`DiskFullError` when for want
    of space), so a log never ends in a partial row a resume could misread."""
    data = text.encode()
    with path.open("ab") as f:
        size = f.tell()
        try:
            f.write(data)
            f.flush()
        except OSError as e:
            try:
                f.truncate(size)
            except OSError:
                pass
            raise (DiskFullError(path, e) if no_space(e) else e) from e


def write_or_remove(path: pathlib.Path, write) -> None:
    """Write ``path`` through ``write(binary file)``, flushed to the disk; on any failure the
    partial file is removed (it holds space a full disk needs) and the error raised, as
    :class:`DiskFullError` when for want of space."""
    try:
        with path.open("wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as e:
        path.unlink(missing_ok=True)
        cause = next((c for c in (e, e.__cause__, e.__context__) if no_space(c)), None)
        if cause is not None:
            raise DiskFullError(path, cause) from e
        raise


class MetricsWriter:
    """Appends one CSV row per epoch; columns fixed by the first row written."""

    def __init__(self, path: pathlib.Path):
        self.path = path
        self.columns: list[str] | None = None
        if path.exists():
            with path.open() as f:
                header = f.readline().strip()
            self.columns = header.split(",") if header else None

    def truncate_after(self, epoch: int) -> None:
        """Drop rows of epochs > ``epoch`` (work after the last checkpoint, lost in a crash)."""
        if not self.path.exists():
            return
        rows = read_metrics(self.path)
        kept = [r for r in rows if int(float(r["epoch"])) <= epoch]
        tmp = self.path.with_suffix(".tmp")
        with tmp.open("w", newline="") as f:
            if self.columns:
                w = csv.DictWriter(f, self.columns)
                w.writeheader()
                w.writerows(kept)
        os.replace(tmp, self.path)

    def write(self, row: dict[str, Any]) -> None:
        new = self.columns is None
        if new:
            self.columns = list(row)
        extra = [k for k in row if k not in self.columns]
        if extra:  # a run written by an earlier version, resumed: widen the header, old rows blank
            rows = read_metrics(self.path)
            self.columns += extra
            tmp = self.path.with_suffix(".tmp")
            with tmp.open("w", newline="") as f:
                w = csv.DictWriter(f, self.columns)
                w.writeheader()
                w.writerows(rows)
            os.replace(tmp, self.path)
        buf = io.StringIO()
        w = csv.DictWriter(buf, self.columns)
        if new:
            w.writeheader()
        w.writerow({k: _fmt(row.get(k, "")) for k in self.columns})
        append_whole(self.path, buf.getvalue())


class JsonLog:
    """One JSON object per line and epoch (GRIMGEP's per-cluster statistics)."""

    def __init__(self, path: pathlib.Path):
        self.path = path

    def write(self, record: dict) -> None:
        append_whole(self.path, json.dumps(record) + "\n")

    def truncate_after(self, epoch: int) -> None:
        """Drop the records of epochs > ``epoch`` (and a last line cut short by a crash)."""
        if not self.path.exists():
            return
        lines = self.path.read_text().splitlines()
        kept = []
        for i, line in enumerate(lines):
            try:
                e = json.loads(line)["epoch"]
            except (json.JSONDecodeError, KeyError, TypeError) as err:
                if i == len(lines) - 1:  # the write a crash interrupted
                    break
                raise RunFileError(
                    self.path,
                    f"line {i + 1} is not a JSON record with an epoch ({err})",
                    "delete the file to resume without the earlier records, or pass --overwrite to start again",
                ) from None
            if e <= epoch:
                kept.append(line)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text("".join(line + "\n" for line in kept))
        os.replace(tmp, self.path)


#: The suffix of a log file's compressed form in an archive (``grimgep archive``): the same text, xz.
COMPRESSED = ".xz"


def log_path(path: pathlib.Path) -> pathlib.Path:
    """The file a reader of the log ``path`` reads: ``path`` itself, or its compressed form
    (``path`` + :data:`COMPRESSED`, an archive's) when only that exists; ``path`` when neither does
    (the reader's error then names it)."""
    path = pathlib.Path(path)
    packed = path.with_name(path.name + COMPRESSED)
    return packed if not path.exists() and packed.exists() else path


def has_log(path: pathlib.Path) -> bool:
    """Whether the log ``path`` exists, plain or compressed."""
    return log_path(path).exists()


def read_text(path: pathlib.Path) -> str:
    """The text of the log ``path``, plain or compressed (:func:`log_path`)."""
    p = log_path(path)
    if p.name.endswith(COMPRESSED):
        with lzma.open(p, "rt", newline="") as f:
            return f.read()
    return p.read_text()


def read_jsonl(path: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in read_text(path).splitlines() if line]


def _fmt(v: Any) -> Any:
    if isinstance(v, np.generic):  # numpy scalars are written as plain numbers, not "np.float64(...)"
        v = v.item()
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return v


def read_metrics(path: pathlib.Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(read_text(path), newline="")))


def is_timing(column: str) -> bool:
    """Whether a ``metrics.csv`` column measures time (``wall_time``, ``time_*``), not a result:
    what two runs that compute the same may differ in (:func:`grimgep.training.columns.is_timing`)."""
    return columns.is_timing(column)


def results_only(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """``metrics.csv`` rows without their timing columns (:func:`is_timing`)."""
    return [{k: v for k, v in r.items() if not is_timing(k)} for r in rows]


def read_complete_metrics(path: pathlib.Path) -> tuple[list[dict[str, str]], bool]:
    """The rows of a ``metrics.csv`` that may be being written: ``(rows, partial)``. A last line
    without its newline, or with fewer fields than the header, is a row still being written; it is
    left out and ``partial`` is True."""
    text = read_text(path)
    lines = text.splitlines(keepends=True)
    partial = bool(lines) and not lines[-1].endswith("\n")
    if partial:
        lines = lines[:-1]
    rows = list(csv.DictReader(lines))
    if rows and any(v is None for v in rows[-1].values()):
        rows, partial = rows[:-1], True
    return rows, partial


def read_cluster_records(path: pathlib.Path) -> tuple[list[ClusterRecord], bool]:
    """A run's ``clusters.jsonl`` as typed records, ``(records, partial)`` as :func:`read_complete_jsonl`."""
    records, partial = read_complete_jsonl(path)
    try:
        return [ClusterRecord.from_json(r) for r in records], partial
    except ValueError as e:
        raise RunFileError(path, str(e), "it was not written by a GRIMGEP run of grimgep") from None


def read_complete_jsonl(path: pathlib.Path) -> tuple[list[dict], bool]:
    """The records of a ``.jsonl`` log that may be being written: ``(records, partial)``; a last
    line without its newline or that is not JSON yet is left out (``partial`` True). A damaged
    line before the last is a :class:`RunFileError`."""
    lines = read_text(path).splitlines(keepends=True)
    records, partial = [], False
    for i, line in enumerate(lines):
        last = i == len(lines) - 1
        if last and not line.endswith("\n"):
            partial = True
            break
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as e:
            if last:
                partial = True
                break
            raise RunFileError(path, f"line {i + 1} is not JSON ({e})", "the file is damaged") from None
    return records, partial


#: Key of the one-entry dict a numpy array travels in through a checkpoint (as a tensor).
_NDARRAY = "__ndarray__"


def to_checkpoint(x: Any) -> Any:
    """``x`` with every numpy array as ``{"__ndarray__": tensor}`` (same dtype and values) and
    numpy scalars as Python ones: what ``torch.load(weights_only=True)`` reads back, so a
    checkpoint holds tensors, arrays and plain values only and loading one runs no code."""
    import torch

    if isinstance(x, np.ndarray):
        if x.dtype == object:
            raise TypeError("a checkpoint cannot hold object arrays; store plain arrays")
        if not (x.flags.writeable and (x.flags.c_contiguous or x.flags.f_contiguous)):
            x = np.array(x, copy=True, order="K")  # from_numpy needs a writeable array; K keeps the layout
        return {_NDARRAY: torch.from_numpy(x)}  # shares memory (the view's extent only): no copy of the buffer
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, dict):
        return {k: to_checkpoint(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(to_checkpoint(v) for v in x)
    if x is None or isinstance(x, (bool, int, float, str, torch.Tensor)):
        return x
    raise TypeError(
        f"a checkpoint holds tensors, arrays and plain values only, not {type(x).__name__}; "
        "store its parameters as arrays"
    )


def from_checkpoint(x: Any) -> Any:
    """The inverse of :func:`to_checkpoint`."""
    if isinstance(x, dict):
        if len(x) == 1 and _NDARRAY in x:
            return x[_NDARRAY].cpu().numpy()
        return {k: from_checkpoint(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(from_checkpoint(v) for v in x)
    return x


def _first_line(e: Exception) -> str:
    text = next((x.strip() for x in str(e).splitlines() if "error" in x.lower() and x.strip()), str(e))
    return f"{type(e).__name__}: {text[:160]}"


def save_checkpoint(run_dir: pathlib.Path, state: dict) -> None:
    """Write atomically, keeping the one before as ``checkpoint.prev.pt``: a crash mid-write
    leaves the latest checkpoint intact, and a damaged latest one still has a predecessor."""
    import torch

    tmp = run_dir / (CHECKPOINT + ".tmp")
    write_or_remove(tmp, lambda f: torch.save(to_checkpoint(state), f))
    latest = run_dir / CHECKPOINT
    if latest.exists():  # checkpoint.pt exists at every moment: a crash here loses nothing
        prev_tmp = run_dir / (PREV_CHECKPOINT + ".tmp")
        prev_tmp.unlink(missing_ok=True)
        try:
            os.link(latest, prev_tmp)
        except OSError:  # a file system without hard links
            try:
                write_or_remove(prev_tmp, lambda f: f.write(latest.read_bytes()))
            except BaseException:
                tmp.unlink(missing_ok=True)
                raise
        os.replace(prev_tmp, run_dir / PREV_CHECKPOINT)
    os.replace(tmp, latest)


def _read_checkpoint(path: pathlib.Path, device: Any = "cpu") -> dict:
    """A checkpoint file's dict; :class:`RunFileError` when it is not a whole grimgep checkpoint.
    Read with ``weights_only=True``: a file holding anything but tensors and plain values (e.g.
    pickled objects) is refused, never executed."""
    import torch

    if not path.exists():
        raise FileNotFoundError(path)
    if path.stat().st_size == 0:
        raise RunFileError(path, "is empty", "")
    try:
        d = from_checkpoint(torch.load(path, map_location=device, weights_only=True))
    except pickle.UnpicklingError as e:
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(e))
        if found is None:  # random bytes, a truncated file
            raise RunFileError(path, f"cannot be read as a checkpoint ({_first_line(e)})", "") from None
        raise PickledCheckpointError(
            path,
            f"holds pickled objects ({found.group(1)}), not only tensors and plain values, "
            "as checkpoints of grimgep before 0.2 did; it is not loaded, since loading it could "
            "run code",
            "",
        ) from None
    except Exception as e:  # truncated zip, random bytes, a pickle of something else
        raise RunFileError(
            path, f"cannot be read as a checkpoint ({type(e).__name__}: {str(e).split('. ')[0][:160]})", ""
        ) from None
    missing = [k for k in CHECKPOINT_KEYS if not isinstance(d, dict) or k not in d]
    if missing:
        raise RunFileError(path, f"is not a grimgep checkpoint (it lacks {', '.join(missing)})", "")
    return d


def load_checkpoint(run_dir: pathlib.Path, device: Any = "cpu") -> dict:
    """The run's latest checkpoint; a damaged one is reported with what can be done about it."""
    run_dir = pathlib.Path(run_dir)
    path = run_dir / CHECKPOINT
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} has no {CHECKPOINT}: train (or resume) the run first")
    try:
        return _read_checkpoint(path, device)
    except PickledCheckpointError as e:
        raise PickledCheckpointError(
            path, e.problem, f"if you trust this run folder, convert its checkpoints: grimgep upgrade {run_dir} --trust"
        ) from None
    except RunFileError as e:
        raise RunFileError(path, e.problem, damaged_checkpoint_remedy(run_dir)) from None


def damaged_checkpoint_remedy(run_dir: pathlib.Path) -> str:
    """What to do about a damaged latest checkpoint: use the previous one if it is whole."""
    prev = run_dir / PREV_CHECKPOINT
    if prev.exists():
        try:
            epoch = int(_read_checkpoint(prev)["epoch"])
        except RunFileError:
            pass
        else:
            return (
                f"the previous checkpoint ({PREV_CHECKPOINT}, epoch {epoch}) is whole: to continue from it, "
                f"move it in place (mv {prev} {run_dir / CHECKPOINT}) and resume; "
                "or pass --overwrite to start the run again"
            )
    return "no earlier checkpoint is kept: pass --overwrite to start the run again, or choose another --run-dir"


def check_metrics(run_dir: pathlib.Path, epoch: int) -> None:
    """The metrics of a run to resume from a checkpoint of ``epoch``: rows 1..epoch, each once."""
    path = run_dir / METRICS
    remedy = (
        "restore the file, or pass --overwrite to start the run again"
        if epoch
        else "pass --overwrite to start the run again"
    )
    if not path.exists():
        if epoch:
            raise RunFileError(
                path,
                f"is missing, but the checkpoint is at epoch {epoch}: the metrics of epochs 1-{epoch} would be lost",
                remedy,
            )
        return
    try:
        rows = read_metrics(path)
        epochs = [int(float(r["epoch"])) for r in rows]
    except (KeyError, ValueError, TypeError, csv.Error, UnicodeDecodeError) as e:
        raise RunFileError(
            path, f"is not a metrics table with an 'epoch' column ({type(e).__name__}: {e})", remedy
        ) from None
    kept = [e for e in epochs if e <= epoch]
    if kept != list(range(1, epoch + 1)):
        seen = set(kept)
        lost = [e for e in range(1, epoch + 1) if e not in seen]
        twice = sorted({e for e in kept if kept.count(e) > 1})
        what = (
            f"lacks the rows of epochs {_span(lost)}"
            if lost
            else f"holds epochs {_span(twice)} more than once"
            if twice
            else "has its rows out of order"
        )
        raise RunFileError(path, f"{what} (the checkpoint is at epoch {epoch})", remedy)


def logged_epochs(run_dir: pathlib.Path) -> int:
    """The last epoch in ``metrics.csv`` (0 when it has no rows or does not exist)."""
    path = run_dir / METRICS
    if not path.exists():
        return 0
    try:
        return max((int(float(r["epoch"])) for r in read_metrics(path)), default=0)
    except (KeyError, ValueError, TypeError, csv.Error) as e:
        raise RunFileError(
            path,
            f"is not a metrics table with an 'epoch' column ({type(e).__name__}: {e})",
            "pass --overwrite to start the run again",
        ) from None


def _span(xs: list[int]) -> str:
    return ", ".join(map(str, xs[:8])) + (f" and {len(xs) - 8} more" if len(xs) > 8 else "")
