"""The readers give the same values from a packed archive as from the plain one.

    python dev/archive_check.py [ARCHIVE ...]     # default: every run archive under docs/

For each archive (a folder of archived runs, as `grimgep archive` writes them), a plain copy and a
packed copy (`grimgep archive --compact`; a packed archive is first unpacked into the plain copy)
are made in a temporary folder; then every reader that builds a committed table runs on both:
`grimgep report`, `grimgep table` (each test set), `grimgep chain`, and every run's typed records
(`metrics.csv` rows, `clusters.jsonl` records but their `histories`, which a packed archive keeps
every 25th epoch). The texts and records must be equal, value by value; the paths in the texts are
the only difference allowed. Prints what it compared and the archives' sizes; exits 1 on a difference.
"""

from __future__ import annotations

import dataclasses
import pathlib
import shutil
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from grimgep.suite import archive  # noqa: E402
from grimgep.training import runs  # noqa: E402

#: The committed run archives and the extra folders read with each (the probe beside the horizon runs).
ARCHIVES = {
    "docs/horizon/runs": ["docs/horizon/probe"],
    "docs/perf-3d/runs": [],
    "docs/perf-2d/runs": [],
}


def plain_copy(src: pathlib.Path, dest: pathlib.Path) -> None:
    """``src`` as a plain archive in ``dest`` (packed logs unpacked; histories as the packed form holds them)."""
    shutil.copytree(src, dest)
    for packed in list(dest.rglob("*" + runs.COMPRESSED)):
        plain = packed.with_name(packed.name.removesuffix(runs.COMPRESSED))
        plain.write_text(runs.read_text(plain))
        packed.unlink()


def size(root: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file())


def outputs(folders: list[pathlib.Path], cli: list[str]) -> dict[str, str]:
    """Each reader command's output on ``folders``."""
    paths = [str(f) for f in folders]
    commands = {
        "report": ["report", *paths],
        "table": ["table", *paths],
        "chain": ["chain", *paths, "--window", "150"],
    }
    cfg = next(folders[0].rglob(runs.CONFIG)).read_text()  # one run's config: its test sets
    if '"start"' in cfg:
        commands["table start"] = ["table", *paths, "--test-set", "start"]
    out = {}
    for name, args in commands.items():
        r = subprocess.run([*cli, *args], capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"{name} failed on {paths}: {r.stderr[-2000:]}")
        out[name] = r.stdout
    return out


def records(root: pathlib.Path) -> dict[str, tuple]:
    """Every run's metrics rows and its clusters records without histories, by relative run folder."""
    out = {}
    for run in sorted(p.parent for p in root.rglob(runs.CONFIG)):
        metrics = runs.read_metrics(run / runs.METRICS)
        recs = ()
        if runs.has_log(run / runs.CLUSTERS):
            recs = tuple(
                dataclasses.replace(r, histories=None) for r in runs.read_cluster_records(run / runs.CLUSTERS)[0]
            )
        out[str(run.relative_to(root))] = (metrics, recs)
    return out


def main() -> None:
    cli = [sys.executable, "-m", "grimgep.cli"]
    names = sys.argv[1:] or list(ARCHIVES)
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        for name in names:
            extra = ARCHIVES.get(name, [])
            forms = {}
            for form in ("plain", "packed"):
                folders = []
                for i, src in enumerate([name, *extra]):
                    dest = tmp / form / str(i)
                    plain_copy(ROOT / src, dest)
                    if form == "packed":
                        archive.compact(dest)
                    folders.append(dest)
                forms[form] = folders
            before, after = (sum(size(f) for f in forms[k]) for k in ("plain", "packed"))
            texts = {k: outputs(v, cli) for k, v in forms.items()}
            for cmd in texts["plain"]:
                a = texts["plain"][cmd]
                b = texts["packed"][cmd]
                for pf, kf in zip(forms["plain"], forms["packed"]):
                    b = b.replace(str(kf), str(pf))
                if a != b:
                    bad += 1
                    print(f"DIFFERENT: {name}: grimgep {cmd}")
            same_records = all(records(p) == records(k) for p, k in zip(forms["plain"], forms["packed"]))
            bad += not same_records
            print(
                f"{name}{' + ' + ', '.join(extra) if extra else ''}: {'same' if same_records else 'DIFFERENT'} "
                f"records; {', '.join(texts['plain'])}: {'same' if not bad else 'see above'}; "
                f"{before / 2**20:.1f} MB plain, {after / 2**20:.1f} MB packed"
            )
            shutil.rmtree(tmp / "plain")
            shutil.rmtree(tmp / "packed")
    if bad:
        raise SystemExit(1)
    print("SAME: every reader gives the same values from both forms")


if __name__ == "__main__":
    main()
