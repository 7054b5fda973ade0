"""A sweep's results without its checkpoints, kept where they outlive the machine, and brought back.

    grimgep archive SWEEP DEST            # finished runs and the sweep's own files -> DEST
    grimgep archive DEST SWEEP --restore  # DEST's runs -> SWEEP, then `grimgep sweep` skips them

A long sweep may outlive the machine it runs on. What a finished run's
figures and tables need is small (``config.json``, ``metrics.csv``, ``clusters.jsonl``, ``DONE``,
its PNGs): the checkpoints (tens of MB each: the replay buffer's images) are what make a folder
large, and a finished run needs them only for ``grimgep eval`` and ``grimgep gallery``.

``archive`` copies every finished run (a ``DONE`` marker and ``config.json``, ``metrics.csv``)
under ``SWEEP`` into ``DEST`` at the same relative path, every file but its checkpoints and lock,
and the files at ``SWEEP``'s top (``sweep.json``, wall-time logs). Its logs go in compressed
(``metrics.csv.xz``, ``clusters.jsonl.xz``: :data:`PACKED`), and ``clusters.jsonl`` keeps each
cluster's ALP history (``histories``, a 50-epoch window re-logged every epoch, which no reader
uses) only every ``--histories-every`` epochs (25) and at the last, so that a 750-epoch GRIM run
takes about 1.1 MB instead of 13; every other value is kept as written, and every reader
(``grimgep.training.runs.read_text``) reads either form. ``--compact`` converts an archive
written before in place, checking that what the readers get is unchanged before it removes the
plain files. Unfinished runs are left out and named: without their checkpoint they could not
resume. ``restore`` copies the archived runs back into a sweep folder, their logs plain again;
re-running the sweep's command then skips them (they are ``done``) and trains the rest. Neither
overwrites a run file that differs from the one it would write: it stops and names the file.
Top-level files are replaced by newer copies (``sweep.json`` is rewritten by every sweep call),
and said so.
"""

from __future__ import annotations

import dataclasses
import filecmp
import json
import lzma
import pathlib
import shutil

from grimgep.training import runs

#: Files of a run folder never archived: what only resuming an unfinished run or `eval` needs.
LEFT_OUT = (runs.CHECKPOINT, runs.PREV_CHECKPOINT, runs.LOCK)
#: The logs an archive holds compressed (their name + ``runs.COMPRESSED``).
PACKED = (runs.METRICS, runs.CLUSTERS)
#: An archive's ``clusters.jsonl`` keeps ``histories`` at the epochs that are multiples of this, and the last
#: (every 25th epoch: half a history window, so consecutive kept histories overlap by half).
HISTORIES_EVERY = 25
#: xz preset of the packed logs (9: a dictionary the size of a 750-epoch run's clusters.jsonl).
XZ_PRESET = 9


def thin_histories(text: str, every: int) -> str:
    """``clusters.jsonl`` text with ``histories`` left out of every line whose epoch is neither a
    multiple of ``every`` nor the last; every other value as written (``every`` 1: all kept)."""
    if every < 1:
        raise ValueError(f"--histories-every must be >= 1, got {every}")
    lines = [line for line in text.splitlines() if line.strip()]
    records = [json.loads(line) for line in lines]
    last = max((r["epoch"] for r in records), default=0)
    out = []
    for line, r in zip(lines, records):
        if "histories" in r and r["epoch"] % every and r["epoch"] != last:
            del r["histories"]
            line = json.dumps(r)
        out.append(line + "\n")
    return "".join(out)


def packed(name: str, text: str, histories_every: int) -> bytes:
    """The bytes of log ``name`` (one of :data:`PACKED`) in an archive."""
    if name == runs.CLUSTERS:
        text = thin_histories(text, histories_every)
    return lzma.compress(text.encode(), preset=XZ_PRESET)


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
    return (run_dir / runs.DONE).exists() and (run_dir / runs.CONFIG).exists() and runs.has_log(run_dir / runs.METRICS)


def _planned(
    src: pathlib.Path, dest: pathlib.Path, pack: int | None
) -> list[tuple[pathlib.Path, bytes | pathlib.Path]]:
    """What copying run folder ``src`` into ``dest`` writes: ``(target, content)``, the content a file to
    copy or the bytes of a log. ``pack``: archive (logs packed, ``histories`` every ``pack`` epochs);
    None: restore (logs plain, whichever form ``src`` holds)."""
    files = sorted(p for p in src.rglob("*") if p.is_file() and p.name not in LEFT_OUT)
    plan: list[tuple[pathlib.Path, bytes | pathlib.Path]] = []
    for f in files:
        rel = f.relative_to(src)
        log = next((n for n in PACKED if f.name in (n, n + runs.COMPRESSED)), None)
        if log is None:
            plan.append((dest / rel, f))
        elif pack is not None:
            plan.append(
                (dest / rel.with_name(log + runs.COMPRESSED), packed(log, runs.read_text(f.with_name(log)), pack))
            )
        else:
            plan.append((dest / rel.with_name(log), runs.read_text(f.with_name(log)).encode()))
    return plan


def _same(target: pathlib.Path, content: bytes | pathlib.Path) -> bool:
    if isinstance(content, pathlib.Path):
        return filecmp.cmp(content, target, shallow=False)
    return target.read_bytes() == content


def _copy_run(src: pathlib.Path, dest: pathlib.Path, pack: int | None) -> int | None:
    """Copy ``src``'s files (but :data:`LEFT_OUT`) into ``dest`` (:func:`_planned`); None when all were
    there, identical. Checks every file before writing any, so a refusal leaves ``dest`` as it was."""
    todo = []
    for target, content in _planned(src, dest, pack):
        if target.exists():
            if not _same(target, content):
                raise runs.RunExistsError(
                    f"{target} exists and differs from what {src} gives; nothing was copied for this run. Move "
                    "one of them away (they are two different runs, or a run that was continued elsewhere)"
                )
            continue
        todo.append((target, content))
    if not todo:
        return None
    n = 0
    for target, content in todo:
        target.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, pathlib.Path):
            shutil.copy2(content, target)
            n += content.stat().st_size
        else:
            runs.write_or_remove(target, lambda f, c=content: f.write(c))
            n += len(content)
    return n


def archive(sweep: pathlib.Path, dest: pathlib.Path, histories_every: int = HISTORIES_EVERY) -> Report:
    """Copy the finished runs and the top-level files of ``sweep`` into ``dest``, logs packed (module docstring)."""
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
        n = _copy_run(run_dir, dest / run_dir.relative_to(sweep), histories_every)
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
        n = _copy_run(run_dir, target, None)
        (rep.already_there if n is None else rep.copied_runs).append(str(rel))
        rep.bytes += n or 0
    for f in sorted(p for p in archived.iterdir() if p.is_file()):
        if not (sweep / f.name).exists():
            sweep.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, sweep / f.name)
            rep.top_files.append(f.name)
            rep.bytes += f.stat().st_size
    return rep


@dataclasses.dataclass
class CompactReport:
    converted: list[str]  # run folders whose plain logs were packed
    already: list[str]  # run folders already packed
    before: int  # bytes of the plain logs converted
    after: int  # bytes of their packed form

    def summary(self) -> str:
        return (
            f"{len(self.converted)} run(s) packed ({self.before / 2**20:.1f} MB of logs -> "
            f"{self.after / 2**20:.1f} MB), {len(self.already)} already packed"
        )


def compact(root: pathlib.Path, histories_every: int = HISTORIES_EVERY) -> CompactReport:
    """Bring the finished runs of the archive ``root`` to the current packed form, in place: a plain
    log is packed, and a packed one written by an earlier rule is packed again. Each new file is read
    back and must equal what the packing gives from the old one before the old one is replaced."""
    root = pathlib.Path(root)
    folders = [d for d in run_folders(root) if is_finished(d)]
    if not folders:
        raise runs.RunNotFoundError(f"{root} holds no finished run folder: nothing to compact")
    rep = CompactReport([], [], 0, 0)
    for run_dir in folders:
        changed = False
        for name in PACKED:
            plain, target = run_dir / name, run_dir / (name + runs.COMPRESSED)
            if plain.exists() and target.exists():
                raise runs.RunExistsError(f"{target} and {plain} both exist; remove the one that is not the run's")
            source = plain if plain.exists() else target if target.exists() else None
            if source is None:
                continue
            text = runs.read_text(plain)
            data = packed(name, text, histories_every)
            if source == target and target.read_bytes() == data:
                continue  # packed by the current rule already
            tmp = target.with_name(target.name + ".new")
            runs.write_or_remove(tmp, lambda f, b=data: f.write(b))
            with lzma.open(tmp, "rt", newline="") as f:
                back = f.read()
            if back != (thin_histories(text, histories_every) if name == runs.CLUSTERS else text):
                tmp.unlink()
                raise RuntimeError(f"{tmp} does not read back as {source}; {source} was kept")
            rep.before += source.stat().st_size
            rep.after += len(data)
            tmp.replace(target)
            if source == plain:
                plain.unlink()
            changed = True
        (rep.converted if changed else rep.already).append(str(run_dir.relative_to(root)))
    return rep
