"""GRIMGEP's own time per epoch, before vs after the cheaper GMM fit, in a two-run sweep.

Run: ``.venv/bin/python benchmarks/bench_grim_share.py`` (about 9 minutes on the 2-core machine;
``--epochs 6 --at-epoch 10 --rounds 2 --presets repro-2d repro-3d``). Prints Markdown tables.

**(b) GRIMGEP's share of a reduced epoch.** Two training processes at once, one torch thread each,
as in a sweep: two runs (seeds 0 and 1) of ``experiments.get(preset).base()`` with sampler
`grim-countbased` (evaluation off), for `repro-2d`, then for `repro-3d`. Each pair runs first the
code *before* (the old ``fit_gmm``, copied below as :func:`fit_gmm_before`: a plain GaussianMixture
per k, AIC by an extra ``gmm.aic`` pass, OpenBLAS with its own threads, in the 3D embedder's PCA
too), then this checkout's code (*after*). Each run is warmed up, moved to epoch ``--at-epoch``
(the steady reward-VAE schedule: 75 batches every 3rd epoch), runs one untimed epoch (the first
fit), waits for the other, and then times ``--epochs`` epochs; a run that is done keeps running
untimed epochs until the other is done too, so both cores stay busy. GRIMGEP's share: the sum of
``time_sampler`` over the sum of ``time_rollout + time_vae + time_sac + time_sampler`` (evaluation
and logging excluded). (Up to ``issue20-v1``'s parent, ``time_sampler`` held `add_states` twice:
``Grimgep.end_epoch`` added it to its seconds and ``Trainer.run_epoch`` added the call it timed
itself; it is counted once since, which matters in 3D: the ONNX backbone on the ~510 new states.)

**(a) fit_gmm alone**, on realistic embeddings: the fit inputs (subsample, rng state, the
embedder's drift map) the *after* runs of (b) recorded epoch by epoch, refitted by the code before,
the code after (cold: the default) and the code after with ``gmm_warm_start`` (each k chained from
the previous epoch's fit through the drift map), again 2D and 3D in two processes at once, the
variants taking turns epoch by epoch, ``--rounds`` times. Besides the times: whether the selected k
is the one of before, and the log-likelihood per state of the selected model against before's.

Other processes on the machine (e.g. tests) skew both sides alike only if they run all along: the
CPU seconds used by processes outside this benchmark during each phase are printed with the tables.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import multiprocessing as mp
import os
import pathlib
import pickle
import tempfile
import time
import warnings

import numpy as np

PHASES = ("time_rollout", "time_vae", "time_refresh", "time_sac", "time_sampler")
PARTS = ("add_states", "embedder_train", "embed_stored", "gmm_fit", "predict", "alp")
PRESETS = ("repro-2d", "repro-3d")


def fit_gmm_before(x, cfg, rng, warm=None, drift=None):
    """``grimgep.grim.clustering.fit_gmm`` before this change (commit 8569582), verbatim but for
    the ignored ``warm`` / ``drift`` arguments the wrapper passes now."""
    from sklearn.mixture import GaussianMixture

    ks = [cfg.n_clusters] if cfg.n_clusters else list(cfg.aic_candidates)
    ks = [k for k in ks if k <= len(x)] or [1]
    best, best_aic, aics = None, np.inf, {}
    for k in ks:
        gmm = GaussianMixture(
            k,
            covariance_type=cfg.gmm_covariance,
            max_iter=cfg.gmm_max_iter,
            reg_covar=1e-4,
            random_state=int(rng.integers(2**31)),
        )
        gmm.fit(x)
        aic = float(gmm.aic(x))
        aics[k] = aic
        if aic < best_aic:
            best, best_aic = gmm, aic
    return best, aics


def use_code_before() -> None:
    """This process runs GRIMGEP's GMM fit and PCA as before: the old fit_gmm, BLAS unlimited."""
    from grimgep.grim import clustering, wrapper

    wrapper.fit_gmm = fit_gmm_before
    clustering.blas_threads = contextlib.nullcontext


def train_worker(preset, code, seed, args, out, barrier, done, me) -> None:
    """One run of (b): warm up, one untimed epoch, then ``args.epochs`` timed ones (recorded to ``out``)."""
    warnings.simplefilter("ignore")
    from grimgep.grim import wrapper
    from grimgep.perf import tune_malloc
    from grimgep.suite import experiments
    from grimgep.training.loop import Trainer

    tune_malloc()
    if code == "before":
        use_code_before()
    fits, recording = [], [code == "after" and seed == 0]
    real = wrapper.fit_gmm

    def spy(x, cfg, rng, warm=None, drift=None):
        if recording[0]:
            fits.append({"x": x.copy(), "rng": rng.bit_generator.state, "drift": drift, "cfg": cfg})
        return real(x, cfg, rng, warm, drift)

    wrapper.fit_gmm = spy
    base = experiments.get(preset).base()
    cfg = dataclasses.replace(
        base,
        sampler=dataclasses.replace(base.sampler, name="grim-countbased"),
        eval_every=10**9,
        epochs=10**9,
        seed=seed,
    )
    with tempfile.TemporaryDirectory() as d:
        tr = Trainer(cfg, pathlib.Path(d))
        tr.progress = False
        tr.phases.warmup()
        tr.phases.epoch = args.at_epoch
        tr.run_epoch()  # GRIMGEP's first fit
        barrier.wait()
        rows = []
        for _ in range(args.epochs):
            log = tr.run_epoch()
            rows.append({**{k: log.row[k] for k in PHASES}, **log.clusters["timings"], "k": log.clusters["n_clusters"]})
        recording[0] = False
        n_states = tr.parts.buffer.n_states
        done[me].set()
        while not all(e.is_set() for e in done):  # keep the other run's core as busy as it was
            tr.run_epoch()
    with open(out, "wb") as f:
        pickle.dump({"rows": rows, "fits": fits, "n_states": n_states}, f)


def refit(variant, rec, warm):
    """One recorded fit by one variant: (seconds, selected k, mean log-likelihood, AICs)."""
    from grimgep.grim.clustering import fit_gmm

    rng = np.random.default_rng()
    rng.bit_generator.state = rec["rng"]
    x, cfg = rec["x"], rec["cfg"]
    t0 = time.perf_counter()
    if variant == "before":  # BLAS with its own threads, as before
        gmm, aics = fit_gmm_before(x, cfg, rng)
    elif variant == "after":
        gmm, aics = fit_gmm(x, dataclasses.replace(cfg, gmm_warm_start=False), rng)
    else:
        gmm, aics = fit_gmm(x, dataclasses.replace(cfg, gmm_warm_start=True), rng, warm, rec["drift"])
    return time.perf_counter() - t0, gmm.n_components, float(gmm.score(x)), aics


def replay_worker(preset, fits_path, args, out, barrier, done, me) -> None:
    """(a): the recorded fits of one preset by each variant in turn, ``args.rounds`` times."""
    warnings.simplefilter("ignore")
    import torch

    torch.set_num_threads(1)  # as the training process had
    with open(fits_path, "rb") as f:
        fits = pickle.load(f)["fits"]
    variants = ("before", "after", "warm")
    res = {v: [] for v in variants}
    barrier.wait()
    rounds = 0
    while rounds < args.rounds or not all(e.is_set() for e in done):
        warm: dict = {}
        for i, rec in enumerate(fits):
            order = variants[i % 3 :] + variants[: i % 3]  # turns: each variant first as often
            for v in order:
                r = refit(v, rec, warm)
                if rounds < args.rounds:
                    res[v].append((rounds, i, *r))
        rounds += 1
        if rounds == args.rounds:
            done[me].set()
    with open(out, "wb") as f:
        pickle.dump(res, f)


# -- other processes' CPU time, for the report -----------------------------------------------------------
def _proc_table() -> dict[int, tuple[int, float]]:
    """pid -> (parent pid, CPU seconds) of every live process."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(stat.parent.name)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick)
    return out


def _others(table: dict[int, tuple[int, float]]) -> dict[int, float]:
    """CPU seconds of the processes that are not this benchmark or its descendants."""
    me = os.getpid()

    def ours(pid: int) -> bool:
        seen = 0
        while pid > 1 and seen < 64:
            if pid == me:
                return True
            pid = table.get(pid, (0, 0.0))[0]
            seen += 1
        return False

    return {pid: cpu for pid, (_, cpu) in table.items() if not ours(pid)}


def run_pair(target, jobs, args) -> tuple[list, float, float]:
    """``target(*job, args, out, barrier, done, me)`` for both jobs at once; returns their results,
    the wall seconds, and the CPU seconds other processes used meanwhile."""
    ctx = mp.get_context("spawn")
    barrier, done = ctx.Barrier(len(jobs)), [ctx.Event() for _ in jobs]
    before = _others(_proc_table())
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        outs = [pathlib.Path(d) / f"{i}.pkl" for i in range(len(jobs))]
        procs = [
            ctx.Process(target=target, args=(*job, args, out, barrier, done, i))
            for i, (job, out) in enumerate(zip(jobs, outs))
        ]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        if any(p.exitcode for p in procs):
            raise RuntimeError(f"a worker failed: exit codes {[p.exitcode for p in procs]}")
        results = [pickle.loads(o.read_bytes()) for o in outs]
    wall = time.perf_counter() - t0
    after = _others(_proc_table())
    other = sum(cpu - before.get(pid, 0.0) for pid, cpu in after.items())
    return results, wall, other


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--epochs", type=int, default=6, help="timed epochs per run (b)")
    p.add_argument("--at-epoch", type=int, default=10, help="epoch the runs are moved to after warm-up")
    p.add_argument("--rounds", type=int, default=2, help="replays of the recorded fits (a)")
    p.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    args = p.parse_args()
    share, load = {}, []
    for preset in args.presets:
        for code in ("before", "after"):
            print(f"(b) {preset}, code {code}: seeds 0 and 1 at once ...", flush=True)
            res, wall, other = run_pair(train_worker, [(preset, code, seed) for seed in (0, 1)], args)
            share[preset, code] = res
            load.append(
                f"(b) {preset} {code}: {wall:.0f} s, other processes {other:.0f} CPU s "
                f"({other / (2 * wall):.0%} of 2 cores)"
            )
    with tempfile.TemporaryDirectory() as d:
        paths = []
        for preset in args.presets:
            path = pathlib.Path(d) / f"{preset}.pkl"
            path.write_bytes(pickle.dumps({"fits": share[preset, "after"][0]["fits"]}))
            paths.append(path)
        print("(a) fit_gmm replays ...", flush=True)
        res, wall, other = run_pair(replay_worker, [(pr, path) for pr, path in zip(args.presets, paths)], args)
        replay = dict(zip(args.presets, res))
        load.append(f"(a): {wall:.0f} s, other processes {other:.0f} CPU s ({other / (2 * wall):.0%} of 2 cores)")
    report(share, replay, args, load)


def report(share, replay, args, load) -> None:
    print()
    print(
        "### (b) GRIMGEP's share of a reduced epoch: two runs of a preset at once (seeds 0 and 1), "
        "one torch thread each\n\n"
        f"GRIM-CountBased, epochs {args.at_epoch + 2} to {args.at_epoch + args.epochs + 1} (metrics.csv numbering) "
        "of both runs; seconds per epoch (mean); share: both runs' epochs summed (each run's in brackets).\n"
    )
    print(
        "| preset | code | phases | GRIMGEP | share | "
        + " | ".join(PARTS)
        + " | buffer | k |\n|---|---|---:|---:|---|"
        + "---:|" * len(PARTS)
        + "---:|---|"
    )
    means = {}
    for preset in args.presets:
        for code in ("before", "after"):
            runs = share[preset, code]
            rows = [row for r in runs for row in r["rows"]]
            tot = sum(sum(row[k] for k in PHASES) for row in rows)
            grim = sum(row["time_sampler"] for row in rows)
            each = [
                sum(row["time_sampler"] for row in r["rows"]) / sum(sum(row[k] for k in PHASES) for row in r["rows"])
                for r in runs
            ]
            n = len(rows)
            means[preset, code] = grim / n
            ks = sorted({row["k"] for row in rows})
            print(
                f"| {preset} | {code} | {tot / n:.2f} | {grim / n:.2f} | {grim / tot:.1%} "
                f"({', '.join(f'{e:.1%}' for e in each)}) | "
                + " | ".join(f"{np.mean([row[k] for row in rows]):.3f}" for k in PARTS)
                + f" | {'/'.join(str(r['n_states']) for r in runs)} | {','.join(map(str, ks))} |"
            )
    print()
    for preset in args.presets:
        b, a = means[preset, "before"], means[preset, "after"]
        print(f"- {preset}: GRIMGEP {b:.2f} -> {a:.2f} s per epoch ({b / a:.2f}x)")
    print(
        f"\n### (a) fit_gmm alone on the recorded embeddings (2D and 3D at once), {args.rounds} rounds\n\n"
        "| preset | fits | before (s) | after (s) | before / after | warm start (s) | after / warm | "
        "same k as before: after, warm | log-lik. per state vs before: after, warm |\n"
        "|---|---:|---:|---:|---:|---:|---:|---|---|"
    )
    for preset in args.presets:
        res = replay[preset]
        t = {v: np.mean([r[2] for r in res[v]]) for v in res}
        k = {v: {(r[0], r[1]): r[3] for r in res[v]} for v in res}
        ll = {v: {(r[0], r[1]): r[4] for r in res[v]} for v in res}
        keys = sorted(k["before"])
        same = {v: sum(k[v][i] == k["before"][i] for i in keys) for v in ("after", "warm")}
        dll = {v: np.mean([ll[v][i] - ll["before"][i] for i in keys]) for v in ("after", "warm")}
        worst = min(ll["warm"][i] - ll["before"][i] for i in keys)
        print(
            f"| {preset} | {len(keys) // args.rounds} | {t['before']:.3f} | {t['after']:.3f} | "
            f"{t['before'] / t['after']:.2f} | {t['warm']:.3f} | {t['after'] / t['warm']:.2f} | "
            f"{same['after']}/{len(keys)}, {same['warm']}/{len(keys)} | "
            f"{dll['after']:+.4f}, {dll['warm']:+.4f} (worst {worst:+.3f}) |"
        )
    print()
    for line in load:
        print(f"- {line}")


if __name__ == "__main__":
    main()
