"""A sweep's results without its checkpoints, kept where they outlive the machine, and brought back.

    grimgep archive SWEEP DEST            # finished runs and the sweep's own files -> DEST
    grimgep archive DEST SWEEP --restore  # DEST's runs -> SWEEP, then `grimgep sweep` skips them

A long sweep outlives a session; a session's machine may not outlive it. What a finished run's
figures and tables need is small (``config.json``, ``metrics.csv``, ``clusters.jsonl``, ``DONE``,
its PNGs): the checkpoints (tens of MB each: the replay buffer's images) are what make a folder
large, and a finished run needs them only for ``grimgep eval`` and ``grimgep gallery``.

``archive`` copies every finished run (a ``DONE`` marker and ``config.json``, ``metrics.csv``)
under ``SWEEP`` into ``DEST`` at the same relative path, every file but its checkpoints and lock,
and the files at ``SWEEP``'s top (``sweep.json``, wall-time logs). Unfinished runs are left out
and named: without their checkpoint they could not resume. ``restore`` copies the archived runs
back into a sweep folder; re-running the sweep's command then skips them (they are ``done``) and
trains the rest. Neither overwrites a run file that differs from the one it would write: it stops
and names the file. Top-level files are replaced by newer copies (``sweep.json`` is rewritten by
every sweep call), and said so.
"""

from __future__ import annotations

import dataclasses
import filecmp
import pathlib
import shutil

from grimgep.training import runs

#: Files of a run folder never archived: what only resuming an unfinished run or `eval` needs.
LEFT_OUT = (runs.CHECKPOINT, runs.PREV_CHECKPOINT, runs.LOCK)


@dataclasses.dataclass
class Report:
    copied_runs: list[str]  # relative paths of the run folders copied
    already_there: list[str]  # run folders whose every file was there, identical
    unfinished: list[str]  # run folders left out (no DONE marker)
    top_files: list[str]  # top-level files copied (replacing older copies)
    bytes: int  # bytes copied

    def summary(self) -> str:
        lines = [
            f"{len(self.copied_runs)} finished run(s) copied ({self.bytes / 2**20:.1f} MB), "
            f"{len(self.already_there)} already there"
        ]
        if self.unfinished:
            lines.append(
                f"left out, unfinished (they resume only from their checkpoints): {', '.join(self.unfinished)}"
            )
        if self.top_files:
            lines.append(f"top-level files copied: {', '.join(self.top_files)}")
        return "\n".join(lines)


def run_folders(root: pathlib.Path) -> list[pathlib.Path]:
    """Every run folder under ``root`` (a folder holding ``config.json``), sorted."""
    return sorted(p.parent for p in root.rglob(runs.CONFIG))


def is_finished(run_dir: pathlib.Path) -> bool:
    return all((run_dir / f).exists() for f in (runs.DONE, runs.CONFIG, runs.METRICS))


def _copy_run(src: pathlib.Path, dest: pathlib.Path) -> int | None:
    """Copy ``src``'s files (but :data:`LEFT_OUT`) into ``dest``; None when all were there, identical.

    Checks every file before writing any, so a refusal leaves ``dest`` as it was."""
    files = sorted(p for p in src.rglob("*") if p.is_file() and p.name not in LEFT_OUT)
    todo = []
    for f in files:
        target = dest / f.relative_to(src)
        if target.exists():
            if not filecmp.cmp(f, target, shallow=False):
                raise runs.RunExistsError(
                    f"{target} exists and differs from {f}; nothing was copied for this run. Move one of "
                    "them away (they are two different runs, or a run that was continued elsewhere)"
                )
            continue
        todo.append((f, target))
    if not todo:
        return None
    n = 0
    for f, target in todo:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, target)
        n += f.stat().st_size
    return n


def archive(sweep: pathlib.Path, dest: pathlib.Path) -> Report:
    """Copy the finished runs and the top-level files of ``sweep`` into ``dest`` (module docstring)."""
    sweep, dest = pathlib.Path(sweep), pathlib.Path(dest)
    if not sweep.is_dir():
        raise runs.RunNotFoundError(f"{sweep} does not exist or is not a folder: give a sweep (or run) folder")
    folders = run_folders(sweep)
    if not folders:
        raise runs.RunNotFoundError(f"{sweep} holds no run folder (no {runs.CONFIG} under it): nothing to archive")
    rep = Report([], [], [], [], 0)
    for run_dir in folders:
        rel = str(run_dir.relative_to(sweep)) or "."
        if not is_finished(run_dir):
            rep.unfinished.append(rel)
            continue
        n = _copy_run(run_dir, dest / run_dir.relative_to(sweep))
        (rep.already_there if n is None else rep.copied_runs).append(rel)
        rep.bytes += n or 0
    top = [] if (sweep / runs.CONFIG).exists() else sorted(p for p in sweep.iterdir() if p.is_file())
    for f in (p for p in top if p.name not in LEFT_OUT and not p.name.endswith(".lock")):
        target = dest / f.name
        if target.exists() and filecmp.cmp(f, target, shallow=False):
            continue
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, target)
        rep.top_files.append(f.name)
        rep.bytes += f.stat().st_size
    return rep


def restore(archived: pathlib.Path, sweep: pathlib.Path) -> Report:
    """Copy the runs archived in ``archived`` back into ``sweep``; top-level files only where absent."""
    archived, sweep = pathlib.Path(archived), pathlib.Path(sweep)
    if not archived.is_dir():
        raise runs.RunNotFoundError(f"{archived} does not exist or is not a folder: give an archive folder")
    folders = [d for d in run_folders(archived) if is_finished(d)]
    if not folders:
        raise runs.RunNotFoundError(f"{archived} holds no finished run folder: nothing to restore")
    rep = Report([], [], [], [], 0)
    for run_dir in folders:
        rel = run_dir.relative_to(archived)
        target = sweep / rel
        if target.exists() and any(target.iterdir()) and not is_finished(target):
            raise runs.RunExistsError(
                f"{target} holds an unfinished run; the archive holds a finished one. Move {target} away to "
                "restore the archived run, or keep it and leave this run out of the restore"
            )
        n = _copy_run(run_dir, target)
        (rep.already_there if n is None else rep.copied_runs).append(str(rel))
        rep.bytes += n or 0
    for f in sorted(p for p in archived.iterdir() if p.is_file()):
        if not (sweep / f.name).exists():
            sweep.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, sweep / f.name)
            rep.top_files.append(f.name)
            rep.bytes += f.stat().st_size
    return rep
