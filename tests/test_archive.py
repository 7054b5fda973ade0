"""`grimgep archive`: a sweep's finished runs without checkpoints, and back."""

from __future__ import annotations

import json
import lzma
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from grimgep.suite import archive
from grimgep.training import runs


def fake_sweep(root: pathlib.Path) -> pathlib.Path:
    """sweep.json; a/seed0 finished (with checkpoints and a lock), a/seed1 unfinished."""
    root.mkdir()
    (root / "sweep.json").write_text('{"experiment": "x"}\n')
    (root / "sweep.lock").write_text("123\n")
    for seed, done in ((0, True), (1, False)):
        d = root / "a" / f"seed{seed}"
        d.mkdir(parents=True)
        (d / runs.CONFIG).write_text(f'{{"seed": {seed}}}\n')
        (d / runs.METRICS).write_text("epoch,x\n1,0.5\n")
        (d / runs.CLUSTERS).write_text('{"epoch": 1}\n')
        (d / runs.CHECKPOINT).write_bytes(b"big" * 100)
        (d / runs.PREV_CHECKPOINT).write_bytes(b"big" * 100)
        (d / runs.LOCK).write_text("1\n")
        (d / "eval").mkdir()
        (d / "eval" / "e.png").write_bytes(b"png")
        if done:
            (d / runs.DONE).write_text("")
    return root


def files(root: pathlib.Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


PACKED_RUN = (runs.CONFIG, runs.METRICS + ".xz", runs.CLUSTERS + ".xz", runs.DONE, "eval/e.png")


def test_archive_keeps_finished_runs_without_checkpoints(tmp_path):
    sweep, dest = fake_sweep(tmp_path / "sweep"), tmp_path / "kept"
    rep = archive.archive(sweep, dest)
    assert rep.copied_runs == ["a/seed0"] and rep.unfinished == ["a/seed1"] and rep.top_files == ["sweep.json"]
    assert files(dest) == {f"a/seed0/{f}" for f in PACKED_RUN} | {"sweep.json"}  # the logs packed
    assert rep.bytes == sum((dest / f).stat().st_size for f in files(dest))
    for log in (runs.METRICS, runs.CLUSTERS):  # read back as written
        assert runs.read_text(dest / "a/seed0" / log) == (sweep / "a/seed0" / log).read_text()
    again = archive.archive(sweep, dest)  # nothing new: nothing copied
    assert again.copied_runs == [] and again.already_there == ["a/seed0"] and again.top_files == []
    (sweep / "sweep.json").write_text('{"experiment": "x", "more": 1}\n')  # rewritten by every sweep call
    assert archive.archive(sweep, dest).top_files == ["sweep.json"]
    assert "more" in (dest / "sweep.json").read_text()


def test_archive_refuses_a_differing_run_file_and_writes_nothing_for_it(tmp_path):
    sweep, dest = fake_sweep(tmp_path / "sweep"), tmp_path / "kept"
    archive.archive(sweep, dest)
    other = lzma.compress(b"epoch,x\n1,0.9\n")  # another run's numbers
    (dest / "a/seed0" / (runs.METRICS + ".xz")).write_bytes(other)
    (dest / "a/seed0" / (runs.CLUSTERS + ".xz")).unlink()
    with pytest.raises(runs.RunExistsError, match="metrics.csv.xz exists and differs"):
        archive.archive(sweep, dest)
    assert (dest / "a/seed0" / (runs.METRICS + ".xz")).read_bytes() == other
    assert not (dest / "a/seed0" / (runs.CLUSTERS + ".xz")).exists()  # checked before anything was written


def test_restore_brings_finished_runs_back_and_refuses_over_an_unfinished_one(tmp_path):
    sweep, dest = fake_sweep(tmp_path / "sweep"), tmp_path / "kept"
    archive.archive(sweep, dest)
    fresh = tmp_path / "fresh"
    rep = archive.restore(dest, fresh)
    assert rep.copied_runs == ["a/seed0"] and rep.top_files == ["sweep.json"]
    plain = {f"a/seed0/{f}" for f in (runs.CONFIG, runs.METRICS, runs.CLUSTERS, runs.DONE, "eval/e.png")}
    assert files(fresh) == plain | {"sweep.json"}  # the logs plain again, as the sweep wrote them
    for f in plain:
        assert (fresh / f).read_bytes() == (sweep / f).read_bytes()
    live = tmp_path / "live"
    (live / "a/seed0").mkdir(parents=True)
    (live / "a/seed0" / runs.CONFIG).write_text('{"seed": 0}\n')
    (live / "a/seed0" / runs.CHECKPOINT).write_bytes(b"partial")
    with pytest.raises(runs.RunExistsError, match="holds an unfinished run"):
        archive.restore(dest, live)


def test_archive_errors_say_what_to_give(tmp_path):
    with pytest.raises(runs.RunNotFoundError, match="does not exist"):
        archive.archive(tmp_path / "nope", tmp_path / "kept")
    (tmp_path / "empty").mkdir()
    with pytest.raises(runs.RunNotFoundError, match="holds no run folder"):
        archive.archive(tmp_path / "empty", tmp_path / "kept")
    with pytest.raises(runs.RunNotFoundError, match="no finished run"):
        archive.restore(tmp_path / "empty", tmp_path / "s")


@pytest.mark.integration
def test_a_restored_sweep_skips_its_archived_runs(tmp_path):
    cli = [sys.executable, "-m", "grimgep.cli"]
    out, kept = tmp_path / "sweep", tmp_path / "kept"
    args = [*cli, "sweep", "smoke-2d", "--out", str(out), "--epochs", "2", "--seeds", "1", "--backend", "local"]
    assert subprocess.run(args, capture_output=True, text=True, timeout=300).returncode == 0
    r = subprocess.run([*cli, "archive", str(out), str(kept)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "2 finished run(s) copied" in r.stdout, r.stderr
    assert not list(kept.rglob(runs.CHECKPOINT))
    fresh = tmp_path / "fresh"  # a new machine: only the archive survived
    r = subprocess.run([*cli, "archive", str(kept), str(fresh), "--restore"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    before = {p: p.read_text() for p in fresh.rglob(runs.METRICS)}
    r = subprocess.run([*args[:6], str(fresh), *args[7:]], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "(2 were already)" in r.stdout, r.stdout + r.stderr
    assert {p: p.read_text() for p in fresh.rglob(runs.METRICS)} == before  # skipped, not retrained


def test_thin_histories_by_hand():
    lines = [{"epoch": e, "alp": [0.1 * e], "histories": [[float(e)]]} for e in range(1, 6)]
    text = "".join(json.dumps(r) + "\n" for r in lines)
    thin = [json.loads(x) for x in archive.thin_histories(text, 2).splitlines()]
    assert [("histories" in r) for r in thin] == [False, True, False, True, True]  # epochs 2, 4 and the last
    assert [r["alp"] for r in thin] == [r["alp"] for r in lines]  # every other value as written
    assert archive.thin_histories(text, 1) == text
    with pytest.raises(ValueError, match="--histories-every must be >= 1"):
        archive.thin_histories(text, 0)


def test_compact_packs_a_plain_archive_in_place_and_the_readers_agree(tmp_path):
    """An archive of the plain form (as written before): packed in place; metrics rows and cluster
    records read the same from both forms, histories kept at the epochs that keep them."""
    sweep = fake_sweep(tmp_path / "sweep")
    recs = [{"epoch": e, "alp": [0.5], "probs": [1.0], "sizes": [3], "histories": [[0.1, 0.2]]} for e in (1, 2, 3)]
    (sweep / "a/seed0" / runs.CLUSTERS).write_text("".join(json.dumps(r) + "\n" for r in recs))
    old = tmp_path / "old"  # the plain form: what archive() wrote before
    old.mkdir()
    for f in ("sweep.json", *(f"a/seed0/{n}" for n in (runs.CONFIG, runs.METRICS, runs.CLUSTERS, runs.DONE))):
        (old / f).parent.mkdir(parents=True, exist_ok=True)
        (old / f).write_bytes((sweep / f).read_bytes())
    plain_rows = runs.read_metrics(old / "a/seed0" / runs.METRICS)
    plain_recs = runs.read_cluster_records(old / "a/seed0" / runs.CLUSTERS)[0]
    rep = archive.compact(old, histories_every=2)
    assert rep.converted == ["a/seed0"] and rep.after < rep.before
    assert files(old) == {f"a/seed0/{f}" for f in PACKED_RUN if f != "eval/e.png"} | {"sweep.json"}
    assert runs.read_metrics(old / "a/seed0" / runs.METRICS) == plain_rows
    packed_recs = runs.read_cluster_records(old / "a/seed0" / runs.CLUSTERS)[0]
    assert [r.histories for r in packed_recs] == [None, [[0.1, 0.2]], [[0.1, 0.2]]]  # epoch 1 thinned
    assert [r.alp for r in packed_recs] == [r.alp for r in plain_recs]
    assert archive.compact(old, histories_every=2).already == ["a/seed0"]  # nothing left to pack
    assert archive.compact(old).converted == ["a/seed0"]  # another rule: packed again, from the packed form
    assert [r.histories for r in runs.read_cluster_records(old / "a/seed0" / runs.CLUSTERS)[0]] == [
        None,
        None,
        [[0.1, 0.2]],
    ]
    (old / "a/seed0" / runs.METRICS).write_text("epoch,x\n")  # both forms: refused, nothing removed
    with pytest.raises(runs.RunExistsError, match="both exist"):
        archive.compact(old)
    assert (old / "a/seed0" / (runs.METRICS + ".xz")).exists()


def test_committed_tables_are_the_same_from_a_packed_archive(tmp_path):
    """The readers on two of perf-2d's committed runs (GRIM and not), in both forms: the same report,
    table and chain, value by value."""
    from grimgep.suite import analysis, chain, report

    src = pathlib.Path(__file__).resolve().parents[1] / "docs" / "perf-2d" / "runs"
    forms = {}
    for form in ("plain", "packed"):
        root = tmp_path / form
        for key in ("countbased-a1", "grim-countbased-a1"):
            d = root / key / "seed0"
            d.mkdir(parents=True)
            for f in (src / key / "seed0").iterdir():  # the committed form, whichever it is, as plain logs
                name = f.name.removesuffix(runs.COMPRESSED)
                if name in (runs.METRICS, runs.CLUSTERS):
                    (d / name).write_text(runs.read_text(f.with_name(name)))
                else:
                    (d / name).write_bytes(f.read_bytes())
        if form == "packed":
            archive.compact(root)
        forms[form] = root
    text = {k: report.report([v], None, 20) + chain.chain([v], 20) for k, v in forms.items()}
    assert text["packed"].replace(str(forms["packed"]), str(forms["plain"])) == text["plain"]
    tables = {k: analysis.find_runs([v]) for k, v in forms.items()}
    for a, b in zip(tables["plain"], tables["packed"]):
        assert a.columns.keys() == b.columns.keys()
        for c in a.columns:
            np.testing.assert_array_equal(a.columns[c], b.columns[c])
