"""Same numbers: fixed-seed `tiny` runs of every goal sampler, with and without GRIMGEP, on both
envs, compared column by column with a recorded reference (all columns but wall times).

A change that must not alter any result (a refactor) passes when every value is identical:

    python dev/same_numbers.py check [--base REV]            # A/B on this machine: REV's code against the work tree
    python dev/same_numbers.py record /tmp/same-new          # the runs, from this checkout
    python dev/same_numbers.py compare dev/same_numbers_ref /tmp/same-new

``check`` records the runs twice on this machine, from a ``git worktree`` of ``--base`` (default
``HEAD``: the last commit, against the uncommitted changes; give the commit before a refactor to
check one that is committed) and from this checkout, and says SAME only when every value is
identical. Floating-point results differ between CPUs in their last bits (the 2D runs' SAC and
VAE values, ``docs/development.md``), so only an A/B on one machine can tell a code change from
the CPU's. It then compares this checkout's runs with the stored reference, a cross-machine check
that reports the largest relative difference of each column and does not decide the verdict.

``--src DIR`` records with the package sources in ``DIR`` (e.g. a ``git worktree`` of an older
commit: ``--src /tmp/old/src``) instead of this checkout's. The reference in
``dev/same_numbers_ref`` was recorded on a 2-core Intel Xeon with AMX and AVX-512 (torch
2.13.0+cpu, numpy 2.4.6, scikit-learn 1.9.1) on 2026-12-18, after the vector-env fix that changed
every Explore3D run (the first step of an episode is no longer dropped); its PlaygroundRGB runs
equal, value for value, those of the code before the fix on that machine. Earlier references:
``54122af``, ``e94d23a`` (AMX), the one before this (AVX2-only AMD EPYC, the code of 0.3).
Floating-point results are only comparable on the same platform, package versions, torch build and
thread count.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "dev" / "same_numbers_ref"
EPOCHS = 3
E2D = "grimgep/PlaygroundRGB-v1"
E3D = "grimgep/Explore3D-v1"
SAMPLERS = ("onlinerig", "skewfit", "countbased")

#: name -> extra `grimgep train tiny` options. Every sampler alone and in GRIMGEP, on both envs,
#: plus GRIM-UNI and the pretrained (ONNX) embedder that `repro-3d` uses.
RUNS: dict[str, list[str]] = {}
for _s in SAMPLERS:
    for _grim in ("", "grim-"):
        RUNS[f"2d-{_grim}{_s}"] = ["--sampler.name", _grim + _s]
        RUNS[f"3d-{_grim}{_s}"] = [
            "--env-id",
            E3D,
            "--test-sets",
            "objects",
            "--eval-parallel",
            "2",
            "--sampler.name",
            _grim + _s,
        ]
RUNS["2d-grim-uni-countbased"] = ["--sampler.name", "grim-countbased", "--cluster-sampling", "uni"]
RUNS["3d-grim-countbased-pretrained"] = RUNS["3d-grim-countbased"] + [
    "--grim.clustering.embedder",
    "pretrained",
    "--grim.clustering.n-clusters",
    "3",
    "--grim.clustering.pca-dim",
    "5",
]

#: Columns that measure time, not results.
TIME_COLUMNS = ("wall_time",)
TIME_PREFIX = "time_"


#: ``--legacy-log-rng``: the training loop's logger draws its state sample from the run's generator,
#: as before 0.3. With it the code of 0.3 must reproduce a reference of 0.2 exactly: the logger's own
#: generator is then shown to be the only change to what a run trains.
LEGACY_LOG_RNG = (
    "import sys; from grimgep.training import loop; init = loop.Trainer.__init__\n"
    "def legacy(self, *a, **k):\n"
    "    init(self, *a, **k); self.recorder.log_rng = lambda epoch: self.rng\n"
    "loop.Trainer.__init__ = legacy\n"
    "from grimgep.cli import main; main(sys.argv[1:])"
)


def record_one(name: str, out: pathlib.Path, src: pathlib.Path | None, legacy: bool = False) -> tuple[str, float]:
    run_dir = out / name
    cmd = [
        sys.executable,
        *(["-c", LEGACY_LOG_RNG] if legacy else ["-m", "grimgep.cli"]),
        "train",
        "tiny",
        "--precision",  # the reference is float32 (tiny's default, auto, is bf16 on AMX CPUs)
        "fp32",
        "--epochs",
        str(EPOCHS),
        "--seed",
        "0",
        *RUNS[name],
        "--run-dir",
        str(run_dir),
    ]
    env = dict(os.environ, PYGLET_HEADLESS="True")
    if src is not None:
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1200)
    if res.returncode != 0:
        raise RuntimeError(f"{name} failed ({' '.join(cmd)}):\n{res.stderr[-3000:]}")
    return name, time.perf_counter() - t0


def record(
    out: pathlib.Path, src: pathlib.Path | None, jobs: int, only: list[str] | None, legacy: bool = False
) -> None:
    names = only or list(RUNS)
    existing = [n for n in names if (out / n).exists()]
    if existing:
        raise SystemExit(f"{out} already holds {', '.join(existing)}; record into a new folder")
    out.mkdir(parents=True, exist_ok=True)
    if src is not None:
        probe = subprocess.run(
            [sys.executable, "-c", "import grimgep; print(grimgep.__file__)"],
            text=True,
            capture_output=True,
            env=dict(os.environ, PYTHONPATH=str(src)),
            check=True,
        )
        print(f"recording with {probe.stdout.strip()}")
    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
        for name, secs in pool.map(lambda n: record_one(n, out, src, legacy), names):
            print(f"  {name}: {secs:.0f} s", flush=True)
    (out / "runs.json").write_text(json.dumps({n: RUNS[n] for n in names}, indent=1) + "\n")


def result_columns(header: list[str]) -> list[str]:
    return [c for c in header if c not in TIME_COLUMNS and not c.startswith(TIME_PREFIX)]


def read(path: pathlib.Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def same(a: str, b: str) -> bool:
    if a == b:
        return True
    try:
        return math.isnan(float(a)) and math.isnan(float(b))
    except ValueError:
        return False


def compare(ref: pathlib.Path, new: pathlib.Path) -> list[str]:
    """Every difference between the two folders' metrics.csv files, as lines (empty: identical)."""
    problems, n_values = [], 0
    new_columns: set[str] = set()
    names = sorted(p.parent.name for p in ref.glob("*/metrics.csv"))
    if not names:
        return [f"{ref} holds no */metrics.csv"]
    for name in names:
        path = new / name / "metrics.csv"
        if not path.exists():
            problems.append(f"{name}: missing in {new}")
            continue
        (h_ref, rows_ref), (h_new, rows_new) = read(ref / name / "metrics.csv"), read(path)
        cols_ref, cols_new = result_columns(h_ref), result_columns(h_new)
        lost, added = sorted(set(cols_ref) - set(cols_new)), sorted(set(cols_new) - set(cols_ref))
        if lost:
            problems.append(f"{name}: columns only in the reference {lost}")
            continue
        if added:  # new log columns: nothing the reference can check, nothing it loses
            new_columns.update(added)
        if len(rows_ref) != len(rows_new):
            problems.append(f"{name}: {len(rows_ref)} rows in the reference, {len(rows_new)} in new")
            continue
        n_values += len(cols_ref) * len(rows_ref)
        for r_ref, r_new in zip(rows_ref, rows_new):
            for c in cols_ref:
                if not same(r_ref[c], r_new[c]):
                    problems.append(f"{name} epoch {r_ref['epoch']} {c}: reference {r_ref[c]}, new {r_new[c]}")
        problems += compare_clusters(name, ref / name / "clusters.jsonl", new / name / "clusters.jsonl")
    n_lines = sum(
        len((ref / n / "clusters.jsonl").read_text().splitlines())
        for n in names
        if (ref / n / "clusters.jsonl").exists()
    )
    print(
        f"compared {len(names)} runs: {n_values} metrics.csv values (all columns but wall times) and "
        f"{n_lines} clusters.jsonl lines (every value but timings)"
    )
    if new_columns:
        print(f"columns new since the reference, not compared: {', '.join(sorted(new_columns))}")
    return problems


#: ``clusters.jsonl`` keys that measure time, not results.
TIME_KEYS = ("timings",)


def compare_clusters(name: str, ref: pathlib.Path, new: pathlib.Path) -> list[str]:
    """Differences between two runs' ``clusters.jsonl`` (GRIMGEP runs), every value but timings."""
    if not ref.exists():
        return [f"{name}: {new.name} exists only in new"] if new.exists() else []
    if not new.exists():
        return [f"{name}: {ref.name} missing in new"]
    a = [json.loads(x) for x in ref.read_text().splitlines()]
    b = [json.loads(x) for x in new.read_text().splitlines()]
    if len(a) != len(b):
        return [f"{name}: {len(a)} clusters.jsonl lines in the reference, {len(b)} in new"]
    out = []
    for la, lb in zip(a, b):
        ka, kb = set(la) - set(TIME_KEYS), set(lb) - set(TIME_KEYS)
        if ka - kb:  # keys only in new are new log fields: nothing the reference can check, nothing it loses
            out.append(f"{name} clusters.jsonl epoch {la.get('epoch')}: keys only in the reference {sorted(ka - kb)}")
        out += [
            f"{name} clusters.jsonl epoch {la.get('epoch')} {k}: reference {la[k]}, new {lb[k]}"
            for k in sorted(ka & kb)
            if la[k] != lb[k]
        ]
    return out


def relative_differences(ref: pathlib.Path, new: pathlib.Path) -> dict[str, float]:
    """Per ``metrics.csv`` column of the runs both folders hold: the largest ``|a - b| / max(|a|, |b|)``
    over every row (0: identical; a value in one folder only, or NaN against a number, counts 1)."""
    out: dict[str, float] = {}
    for path in sorted(ref.glob("*/metrics.csv")):
        other = new / path.parent.name / "metrics.csv"
        if not other.exists():
            continue
        (h_ref, rows_ref), (_, rows_new) = read(path), read(other)
        for r_ref, r_new in zip(rows_ref, rows_new):
            for c in result_columns(h_ref):
                a, b = r_ref.get(c, ""), r_new.get(c, "")
                if same(a, b):
                    d = 0.0
                else:
                    try:
                        x, y = float(a), float(b)
                        d = abs(x - y) / max(abs(x), abs(y)) if not (math.isnan(x) or math.isnan(y)) else 1.0
                    except ValueError:
                        d = 1.0
                out[c] = max(out.get(c, 0.0), d)
    return out


def cross_machine(ref: pathlib.Path, new: pathlib.Path) -> None:
    """Print how this machine's runs differ from the stored reference, column by column (no verdict)."""
    diffs = relative_differences(ref, new)
    differing = {c: d for c, d in sorted(diffs.items(), key=lambda kv: -kv[1]) if d > 0}
    print(
        f"against the stored reference {ref} (another machine's, informative only): {len(differing)} of "
        f"{len(diffs)} columns differ; largest relative difference {max(diffs.values(), default=0.0):.3g}"
    )
    for c, d in list(differing.items())[:25]:
        print(f"  {c}: {d:.3g}")


def worktree(rev: str, parent: pathlib.Path) -> pathlib.Path:
    """A detached ``git worktree`` of ``rev`` under ``parent`` (removed by :func:`drop_worktree`)."""
    path = parent / "base"
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), rev], check=True, capture_output=True
    )
    return path


def drop_worktree(path: pathlib.Path) -> None:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(path)], capture_output=True)


def report(problems: list[str]) -> None:
    if problems:
        print(f"DIFFERENT: {len(problems)} values")
        for p in problems[:50]:
            print("  " + p)
        raise SystemExit(1)
    print("SAME: every value identical")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="run the fixed-seed runs into a new folder")
    r.add_argument("out", type=pathlib.Path)
    c = sub.add_parser("compare", help="compare two recorded folders")
    c.add_argument("ref", type=pathlib.Path)
    c.add_argument("new", type=pathlib.Path)
    k = sub.add_parser("check", help="A/B on this machine: --base's code against the work tree; then the reference")
    k.add_argument("--base", default="HEAD", help="the commit to compare the work tree with (default HEAD)")
    k.add_argument("--ref", type=pathlib.Path, default=REFERENCE, help="the stored cross-machine reference")
    for p in (r, k):
        p.add_argument("--src", type=pathlib.Path, default=None, help="package sources to record with")
        p.add_argument("--jobs", type=int, default=2, help="runs at once")
        p.add_argument("--only", nargs="*", choices=sorted(RUNS), help="a subset of the runs")
        p.add_argument("--legacy-log-rng", action="store_true", help="the logger draws from the run's generator (0.2)")
    a = ap.parse_args()
    if a.cmd == "record":
        record(a.out, a.src, a.jobs, a.only, a.legacy_log_rng)
    elif a.cmd == "compare":
        report(compare(a.ref, a.new))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = pathlib.Path(tmp)
            base = worktree(a.base, tmp)
            try:
                print(f"base: {a.base} ({base})")
                record(tmp / "base-runs", base / "src", a.jobs, a.only, a.legacy_log_rng)
            finally:
                drop_worktree(base)
            print(f"work tree: {a.src or ROOT}")
            record(tmp / "new-runs", a.src, a.jobs, a.only, a.legacy_log_rng)
            cross_machine(a.ref, tmp / "new-runs")
            report(compare(tmp / "base-runs", tmp / "new-runs"))


if __name__ == "__main__":
    main()
