"""Analysis, plots and tables on synthetic run folders with known numbers."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from grimgep.suite import analysis, experiments
from grimgep.suite.experiments import Method
from grimgep.training import config, runs

CATS = ("start", "object", "tv_off", "tv_on")
EPOCHS = 30


def write_run(
    path: pathlib.Path,
    method: Method,
    seed: int,
    perf: np.ndarray,
    tv: np.ndarray,
    eval_every: int = 5,
    labels: bool = False,
    extra: dict[str, np.ndarray] | None = None,
    rooms: bool = True,
    **cfg_fields,
) -> None:
    """A run folder: config.json of ``method``/``seed`` (and ``cfg_fields``), metrics.csv with the
    given columns (``extra``: more columns, (epochs,) each; ``rooms``: the goals' rooms too)."""
    path.mkdir(parents=True)
    cfg = dataclasses.replace(
        method.apply(config.tiny()), seed=seed, epochs=len(tv), eval_every=eval_every, **cfg_fields
    )
    config.save(cfg, path / runs.CONFIG)
    w = runs.MetricsWriter(path / runs.METRICS)
    for e in range(1, len(tv) + 1):
        row = {
            "epoch": e,
            "env_steps": 100 * e,
            "wall_time": float(e),
            "test_success": float(perf[e - 1]) if e % eval_every == 0 else math.nan,
        }
        row["test_object"] = row["test_success"]
        row["test_start"] = 1.0 - row["test_success"]  # the second test set (tiny's: object, start)
        rest = (1.0 - tv[e - 1]) / 3
        row.update({f"goal_frac_{c}": (tv[e - 1] if c == "tv_on" else rest) for c in CATS})
        if rooms:
            row.update({"goal_room_start": rest, "goal_room_object": rest, "goal_room_tv": rest + tv[e - 1]})
        if labels:  # the multi-label shares (here the TV share twice the exclusive one, capped)
            row.update({f"goal_share_{c}": (min(1.0, 2 * tv[e - 1]) if c == "tv_on" else rest) for c in CATS})
        row.update({k: float(v[e - 1]) for k, v in (extra or {}).items()})
        w.write(row)


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> tuple[pathlib.Path, dict]:
    """Skew-Fit and GRIM-Skew-Fit, 3 seeds each, with seeded random curves."""
    root = tmp_path_factory.mktemp("sweep")
    rng = np.random.default_rng(0)
    truth = {}
    for m, tv_level, perf_level in ((Method("skewfit", -0.25), 0.5, 0.2), (Method("grim-skewfit", -0.25), 0.1, 0.5)):
        for seed in range(3):
            tv = np.clip(tv_level + 0.05 * rng.standard_normal(EPOCHS), 0, 1)
            perf = np.clip(perf_level + 0.1 * rng.standard_normal(EPOCHS), 0, 1)
            write_run(root / m.key / f"seed{seed}", m, seed, perf, tv)
            truth[(m, seed)] = (perf, tv)
    return root, truth


def test_smooth_matches_naive_loop() -> None:
    rng = np.random.default_rng(1)
    v = rng.standard_normal((3, 40))
    v[rng.random(v.shape) < 0.3] = np.nan
    v[0, :5] = np.nan
    epochs = np.arange(1, 41) * 2  # every other epoch logged
    for window in (1, 3, 7, 25):
        got = analysis.smooth(v, epochs, window)
        ref = np.full_like(v, np.nan)
        for s in range(3):
            for j in range(40):
                inside = [
                    v[s, i] for i in range(40) if epochs[j] - window < epochs[i] <= epochs[j] and not np.isnan(v[s, i])
                ]
                if inside:
                    ref[s, j] = np.mean(inside)
        np.testing.assert_allclose(got, ref, equal_nan=True)
    np.testing.assert_allclose(analysis.smooth(v, np.arange(40), 1), v, rtol=1e-12, atol=1e-12)


def test_smooth_by_hand() -> None:
    got = analysis.smooth(np.array([[1.0, 2.0, np.nan, 4.0]]), np.array([1, 2, 3, 4]), 2)
    np.testing.assert_allclose(got, [[1.0, 1.5, 2.0, 4.0]])


def test_mean_sem_and_welch_match_numpy_scipy() -> None:
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal((4, 6)), rng.standard_normal((5, 6)) + 1.0
    mean, sem = analysis.mean_sem(a)
    np.testing.assert_allclose(mean, a.mean(0))
    np.testing.assert_allclose(sem, a.std(0, ddof=1) / 2.0)
    np.testing.assert_allclose(analysis.welch_p(a, b), stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert np.isnan(analysis.welch_p(a[:1], b)).all()  # one seed: no test


def test_method_labels_keys_and_references() -> None:
    m = Method("grim-skewfit", -0.25)
    assert m.label == "GRIM-Skew-Fit (α=-0.25)" and m.key == "grim-skewfit-a0.25"
    assert m.reference == Method("skewfit", -0.25)
    uni = Method("grim-countbased", -1.0, "uni")
    assert uni.label == "GRIM-UNI-CountBased (α=-1)" and uni.key == "grim-uni-countbased-a1"
    assert uni.reference == Method("grim-countbased", -1.0, "lp")
    assert Method("onlinerig").label == "OnlineRIG" and Method("onlinerig").reference is None
    den = Method("grim-countbased", -1.0, "lp", "denoised")
    assert den.label == "GRIM-CountBased (α=-1), noise-aware ALP" and den.key == "grim-countbased-a1-denoised"
    assert den.reference == Method("countbased", -1.0) and den != Method("grim-countbased", -1.0)
    fair = Method("grim-countbased", -1.0, fair_start=2)
    assert fair.key == "grim-countbased-a1-fair2" and fair.reference == Method("grim-countbased", -1.0)
    cfg = den.apply(config.tiny())
    assert cfg.grim.alp_estimator == "denoised" and experiments.method_of(cfg) == den
    assert experiments.method_of(Method("grim-countbased", -1.0).apply(cfg)) == Method("grim-countbased", -1.0)
    with pytest.raises(ValueError, match="needs a GRIM-LP method"):
        Method("countbased", -1.0, "lp", "denoised")


def test_a_probe_run_is_its_own_group_after_the_methods() -> None:
    probe = Method("onlinerig", probe=True)
    assert probe.label == "OnlineRIG, oracle goals (probe)" and probe.key == "onlinerig"
    assert probe != Method("onlinerig") and probe.reference is None
    cfg = probe.apply(config.tiny())
    assert cfg.probe and experiments.method_of(cfg) == probe
    assert not Method("onlinerig").apply(cfg).probe  # the method decides, not the base config
    ms = [probe, Method("grim-countbased", -1.0), Method("onlinerig"), Method("countbased", -1.0)]
    assert sorted(ms, key=analysis.method_order) == [ms[2], ms[3], ms[1], probe]


def test_a_probe_that_logged_no_goal_rooms_is_left_out_of_the_rooms_figure_only(tmp_path) -> None:
    """The probe's goals come from the env, not from stored states: no ``goal_room_*`` columns."""
    from grimgep.suite import plots

    rng = np.random.default_rng(0)
    rig, probe = Method("onlinerig"), Method("onlinerig", probe=True)
    for m, rooms in ((probe, False), (rig, True)):  # the probe first: its columns do not decide the panels
        for seed in range(2):
            write_run(tmp_path / ("probe" if m.probe else "rig") / f"seed{seed}", m, seed,
                      rng.random(EPOCHS), rng.random(EPOCHS), rooms=rooms)  # fmt: skip
    groups = analysis.group_by_method(analysis.find_runs([tmp_path]))
    kept, left_out = plots.logged_groups(groups, ["goal_room_start", "goal_room_tv"])
    assert list(kept) == [rig] and left_out == [probe.label]
    assert plots.logged_groups(groups, ["goal_frac_tv_on"]) == (groups, [])
    written = {f.name for f in plots.plot_all(groups, tmp_path / "fig", window=5)}
    assert {"rooms.png", "categories.png", "performance.png"} <= written


@pytest.mark.parametrize("name", sorted(experiments.EXPERIMENTS))
def test_every_experiment_builds_valid_configs(name: str) -> None:
    exp = experiments.get(name)
    grid = exp.runs()
    assert len(grid) == len(exp.methods) * exp.seeds
    keys = {(m.key, s) for m, s, _ in grid}
    assert len(keys) == len(grid)  # no two runs share a folder
    for m, seed, cfg in grid:
        assert experiments.method_of(cfg) == m and cfg.seed == seed
        if m.oracle_lean or m.novelty_fit_k:  # compared with its GRIM method's runs of another experiment
            assert m.reference == dataclasses.replace(m, oracle_lean=0.0, novelty_fit_k=0)
        elif m.cluster_sampling == "uni" or not name.startswith("ablation"):
            assert m.reference is None or m.reference in exp.methods  # every comparison has its reference
    assert experiments.get("paper-3d").seeds == 15 and experiments.get("paper-2d").seeds == 10


def test_an_experiment_can_run_some_of_its_methods() -> None:
    exp = experiments.get("perf-2d")
    grid = exp.runs(seeds=2, epochs=30, methods=("countbased-a1", "grim-countbased-a1"))
    assert [(m.key, s) for m, s, _ in grid] == [
        ("countbased-a1", 0),
        ("grim-countbased-a1", 0),
        ("countbased-a1", 1),
        ("grim-countbased-a1", 1),
    ]
    assert all(cfg.epochs == 30 for _, _, cfg in grid)
    with pytest.raises(ValueError, match="perf-2d has no method 'skewfit-a1' .*countbased-a1"):
        exp.runs(methods=("skewfit-a1",))


def test_unknown_experiment_names_the_choices() -> None:
    with pytest.raises(ValueError, match="quick-2d"):
        experiments.get("nope")


def test_table_numbers_match_scipy(sweep_dir) -> None:
    root, truth = sweep_dir
    groups = analysis.group_by_method(analysis.find_runs([root]))
    epoch = analysis.table_epoch(groups)
    assert epoch == EPOCHS
    rows = {r.method: r for r in analysis.table_rows(groups, 20)}
    sf, grim = Method("skewfit", -0.25), Method("grim-skewfit", -0.25)
    perf = {m: np.array([truth[(m, s)][0][19] for s in range(3)]) for m in (sf, grim)}
    tv = {m: np.array([truth[(m, s)][1][:20].mean() for s in range(3)]) for m in (sf, grim)}
    np.testing.assert_allclose(rows[grim].perf, perf[grim])
    np.testing.assert_allclose(rows[grim].tv, tv[grim])
    assert rows[grim].reference == sf and rows[sf].reference is None
    assert rows[grim].p_perf == pytest.approx(stats.ttest_ind(perf[grim], perf[sf], equal_var=False).pvalue)
    assert rows[grim].p_tv == pytest.approx(stats.ttest_ind(tv[grim], tv[sf], equal_var=False).pvalue)
    md = analysis.to_markdown(list(rows.values()), 20)
    line = next(x for x in md.splitlines() if x.startswith("| GRIM-Skew-Fit"))
    assert f"{tv[grim].mean():.3f} ± {tv[grim].std(ddof=1):.3f}" in line
    assert f"{perf[grim].mean():.3f} ± {perf[grim].std(ddof=1):.3f}" in line
    assert rows[grim].iqm_perf == pytest.approx(stats.trim_mean(perf[grim], 0.25))
    assert rows[grim].iqm_ci[0] <= rows[grim].iqm_perf <= rows[grim].iqm_ci[1]
    assert f"{rows[grim].iqm_perf:.3f} [{rows[grim].iqm_ci[0]:.3f}, {rows[grim].iqm_ci[1]:.3f}]" in line
    tex = analysis.to_latex(list(rows.values()), 20)
    assert r"GRIM-Skew-Fit ($\alpha$=-0.25)" in tex and r"\pm" in tex
    with pytest.raises(ValueError, match="no test performance at epoch 7"):
        analysis.table_rows(groups, 7)


@pytest.mark.integration
def test_plot_and_table_through_the_cli(sweep_dir, tmp_path) -> None:
    root, _ = sweep_dir
    cli = [sys.executable, "-m", "grimgep.cli"]
    out = tmp_path / "fig"
    r = subprocess.run([*cli, "plot", str(root), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    import matplotlib.image

    for stem in ("performance", "categories", "rooms"):  # their content: test_figures_draw_what_the_runs_logged
        img = matplotlib.image.imread(out / f"{stem}.png")  # a PNG that decodes, of a drawn figure
        assert img.ndim == 3 and min(img.shape[:2]) > 200 and img[..., :3].std() > 0.05
        assert (out / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
    again = subprocess.run([*cli, "plot", str(root), "--out", str(out)], capture_output=True, text=True)
    assert again.returncode != 0 and "--overwrite" in again.stderr  # figures are not replaced silently
    r = subprocess.run(
        [*cli, "table", str(root), "--epoch", "20", "--out", str(tmp_path / "tab")], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert "GRIM-Skew-Fit (α=-0.25)" in (tmp_path / "tab" / "table.md").read_text()
    assert r"\begin{tabular}" in (tmp_path / "tab" / "table.tex").read_text()
    bad = subprocess.run([*cli, "table", str(tmp_path / "missing")], capture_output=True, text=True)
    assert bad.returncode != 0 and "does not exist" in bad.stderr


def test_significance_dots_mark_separated_epochs(sweep_dir) -> None:
    """The dots of the TV panel: GRIM vs Skew-Fit differ (0.1 vs 0.5) at every smoothed epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from grimgep.suite import plots

    root, _ = sweep_dir
    groups = analysis.group_by_method(analysis.find_runs([root]))
    fig, ax = plt.subplots()
    col = analysis.tv_column(next(iter(groups.values()))[0].columns)
    assert col == analysis.TV_COLUMN_EXCLUSIVE  # these logs predate the multi-label shares
    plots.panel(ax, groups, col, "tv", 5, 0.05, plots._colors(groups), 100.0)
    dots = [c for c in ax.collections if c.get_offsets().shape[0] and c.__class__.__name__ == "PathCollection"]
    assert len(dots) == 1 and dots[0].get_offsets().shape[0] == EPOCHS
    plt.close(fig)


def test_tv_share_prefers_the_multi_label_column(tmp_path):
    """The table's TV column is `goal_share_tv_on` (TV on and visible) when a run logged it."""
    m = Method("skewfit", -1.0)
    tv = np.full(10, 0.2)
    write_run(tmp_path / "new" / m.key / "seed0", m, 0, np.zeros(10), tv, labels=True)
    write_run(tmp_path / "old" / m.key / "seed0", m, 0, np.zeros(10), tv)
    for sub, want in (("new", 0.4), ("old", 0.2)):
        groups = analysis.group_by_method(analysis.find_runs([tmp_path / sub]))
        (row,) = analysis.table_rows(groups, 10)
        assert row.tv[0] == pytest.approx(want)


@pytest.mark.integration
def test_bandit_figure_and_probability_by_majority(tmp_path) -> None:
    from grimgep.suite import plots

    run = tmp_path / "run"
    run.mkdir()
    log = runs.JsonLog(run / runs.CLUSTERS)
    # epoch 1: clusters mostly tv_on (0.6), start, tv_on (0.1 each); epoch 2: one cluster, object
    log.write(
        {
            "epoch": 1,
            "categories": list(CATS),
            "alp": [0.0, 0.5, 0.1],
            "probs": [0.6, 0.3, 0.1],
            "sizes": [10, 5, 5],
            "composition": [[0, 0, 0.1, 0.9], [1, 0, 0, 0], [0, 0.2, 0.2, 0.6]],
        }
    )
    log.write(
        {
            "epoch": 2,
            "categories": list(CATS),
            "alp": [0.2],
            "probs": [1.0],
            "sizes": [20],
            "composition": [[0.2, 0.5, 0.1, 0.2]],
        }
    )
    epochs, summed = plots.probability_by_majority(runs.read_cluster_records(run / runs.CLUSTERS)[0])
    np.testing.assert_array_equal(epochs, [1, 2])
    np.testing.assert_allclose(summed, [[0.3, 0, 0, 0.7, 0], [0, 1.0, 0, 0, 0]])
    # a cluster none of the logged states fell in counts apart, not as the first category
    np.testing.assert_array_equal(plots.majority([[0, 0, 0, 0], [0, 0.4, 0.6, 0]], 4), [4, 2])
    r = subprocess.run([sys.executable, "-m", "grimgep.cli", "bandit", str(run)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    import matplotlib.image

    img = matplotlib.image.imread(run / "bandit.png")  # its content: test_bandit_figure_draws_a_dot_per_cluster_...
    assert img.ndim == 3 and min(img.shape[:2]) > 200 and (run / "bandit.pdf").read_bytes()[:5] == b"%PDF-"
    again = subprocess.run([sys.executable, "-m", "grimgep.cli", "bandit", str(run)], capture_output=True, text=True)
    assert again.returncode != 0 and "--overwrite" in again.stderr
    bad = subprocess.run([sys.executable, "-m", "grimgep.cli", "bandit", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode != 0 and "grim-* run folder" in bad.stderr


@pytest.mark.integration
def test_plot_writes_cluster_quality_for_grim_runs(tmp_path) -> None:
    from grimgep.suite import plots

    rng = np.random.default_rng(1)
    for m in (Method("skewfit", -1.0), Method("grim-skewfit", -1.0)):
        for seed in range(2):
            path = tmp_path / m.key / f"seed{seed}"
            write_run(path, m, seed, rng.uniform(size=EPOCHS), rng.uniform(size=EPOCHS))
            if m.grim:  # add the cluster-quality columns a grim run logs
                rows = runs.read_metrics(path / runs.METRICS)
                (path / runs.METRICS).unlink()
                w = runs.MetricsWriter(path / runs.METRICS)
                for r in rows:
                    w.write(
                        {
                            **{k: (float(v) if v != "" else math.nan) for k, v in r.items()},
                            "grim_tv_isolation": 0.5,
                            "grim_room_purity": 0.9,
                            "grim_n_clusters": 5,
                        }
                    )
    groups = analysis.group_by_method(analysis.find_runs([tmp_path]))
    written = plots.plot_all(groups, tmp_path / "fig", window=1)
    assert tmp_path / "fig" / "cluster_quality.png" in written


def test_alp_noise_reads_the_logs_and_recomputes_the_noise_aware_bandit(tmp_path) -> None:
    """Two clusters over two epochs, hand-set: cluster 0 (TV-on) has an ALP below its noise,
    cluster 1 one above; the noise-aware bandit then puts (1 - u) + u / 2 on cluster 1."""
    import json

    from grimgep.suite import alp_noise
    from grimgep.training import config as config_mod

    run = tmp_path / "run"
    run.mkdir()
    config_mod.save(config_mod.tiny(), run / "config.json")
    lines = []
    for epoch in (1, 2):
        lines.append(
            {
                "epoch": epoch,
                "alp": [0.10, 0.30],
                "alp_paper": [0.10, 0.30],
                "alp_noise": [0.20, 0.05],
                "alp_shuffled": [0.15, 0.10],
                "probs": [0.5, 0.5],
                "sizes": [10, 30],
                "history_lengths": [4, 4],
                "tv_on_fraction": [0.9, 0.0],
            }
        )
    (run / "clusters.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    pts = alp_noise.points(run)
    assert len(pts) == 4
    u = config_mod.tiny().grim.uniform_share
    assert [p["prob_denoised"] for p in pts[:2]] == pytest.approx([u / 2, 1 - u + u / 2])
    table = alp_noise.summary({"G": [run]})
    tv_row = next(r for r in table if "| TV-on |" in r)
    assert "| 0.1000 | 0.2000 | 0.1500 | 0.00 (2) | 0.500 | " in tv_row and tv_row.endswith(f"| {u / 2:.3f} |")
    other = next(r for r in table if "| other, ? |" in r)
    assert "| 1.00 (2) |" in other
    alp_noise.main([f"G={run}", "--out", str(tmp_path / "out")])
    assert (tmp_path / "out" / "alp_noise.png").exists() and (tmp_path / "out" / "table.md").exists()


def test_iqm_hand_computed_and_batched() -> None:
    assert analysis.iqm(np.array([8, 1, 7, 2, 6, 3, 5, 4.0])) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert analysis.iqm(np.array([0.0, 0.0, 0.0, 10.0])) == 0.0  # one cut from each end
    assert analysis.iqm(np.array([0.2, 0.4, 0.9])) == pytest.approx(0.5)  # n = 3: nothing cut
    x = np.random.default_rng(0).random((50, 11))
    np.testing.assert_allclose(analysis.iqm(x), [stats.trim_mean(row, 0.25) for row in x])


def test_stratified_bootstrap_resamples_within_each_task() -> None:
    """Task 0 holds only 0s and task 1 only 1s: any stratified resample keeps 50% ones, so the
    mean's interval is the single point 0.5 (a plain bootstrap over all 8 scores would spread)."""
    scores = np.array([[0.0, 1.0]] * 4)  # (runs 4, tasks 2)
    lo, hi = analysis.stratified_bootstrap_ci(scores, np.random.default_rng(0), 500, statistic=lambda v: v.mean(-1))
    assert lo == hi == 0.5
    one = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
    lo, hi = analysis.stratified_bootstrap_ci(one, np.random.default_rng(1), 4000, statistic=lambda v: v.mean(-1))
    assert lo == pytest.approx(0.2) and hi == pytest.approx(1.0)  # 2.5% / 97.5% of Binomial(5, 0.6) / 5
    a = analysis.stratified_bootstrap_ci(one, np.random.default_rng(2))
    assert a == analysis.stratified_bootstrap_ci(one, np.random.default_rng(2))  # seeded
    with pytest.raises(ValueError, match="reps > 0"):
        analysis.stratified_bootstrap_ci(one, np.random.default_rng(0), 0)


def test_iqm_bands_hand_values_and_the_naive_loop() -> None:
    """Constant seeds give a band of one point; the batched bands equal a loop over epochs that
    uses the same resampled seeds; an epoch one seed did not log uses the others."""
    v = np.array([[1.0, 0.0, 5.0], [2.0, 0.0, 5.0], [3.0, 0.0, 5.0], [4.0, 0.0, 5.0]])  # (S=4, E=3)
    center, lo, hi = analysis.iqm_bands(v, np.random.default_rng(0), 500)
    np.testing.assert_allclose(center, [2.5, 0.0, 5.0])  # IQM of 1..4: mean of 2, 3
    assert lo[1] == hi[1] == 0.0 and lo[2] == hi[2] == 5.0
    assert 1.0 <= lo[0] <= 2.5 <= hi[0] <= 4.0
    x = np.random.default_rng(1).normal(size=(6, 5))
    c, lo, hi = analysis.iqm_bands(x, np.random.default_rng(2), 300)
    idx = np.random.default_rng(2).integers(0, 6, (300, 6))  # the draws iqm_bands makes first
    for j in range(5):
        boot = [analysis.iqm(x[idx[r], j]) for r in range(300)]
        assert c[j] == pytest.approx(stats.trim_mean(x[:, j], 0.25))
        assert (lo[j], hi[j]) == pytest.approx(tuple(np.quantile(boot, [0.025, 0.975])))
    gap = x.copy()
    gap[0, 3] = np.nan
    c2, lo2, hi2 = analysis.iqm_bands(gap, np.random.default_rng(2), 300)
    assert c2[3] == pytest.approx(stats.trim_mean(x[1:, 3], 0.25)) and lo2[3] <= c2[3] <= hi2[3]
    np.testing.assert_allclose(c2[[0, 1, 2, 4]], c[[0, 1, 2, 4]])
    assert np.isnan(analysis.iqm_bands(np.full((3, 1), np.nan), np.random.default_rng(0))[0][0])
    with pytest.raises(ValueError, match="reps > 0"):
        analysis.iqm_bands(v, np.random.default_rng(0), 0)


def test_plot_draws_iqm_bands_on_request(sweep_dir, tmp_path) -> None:
    from grimgep.suite import plots

    root, _ = sweep_dir
    groups = analysis.group_by_method(analysis.find_runs([root]))
    written = plots.plot_all(groups, tmp_path / "iqm", window=1, stat="iqm")
    assert {p.name for p in written} >= {"performance.png", "categories.png"}
    with pytest.raises(ValueError, match="stat must be one of"):
        plots.plot_all(groups, tmp_path / "bad", stat="median")


def test_readers_of_a_live_sweep_use_what_is_complete_and_say_what_they_skipped(sweep_dir, tmp_path) -> None:
    """A sweep being written: a run folder being created (config only), a run with no row yet, a
    config.json cut short, a metrics row and a clusters.jsonl line cut short mid-write. plot,
    table and bandit give their results from the complete rows and name each thing left out."""
    import shutil

    root, _ = sweep_dir
    live = tmp_path / "live"
    shutil.copytree(root, live)
    m = Method("skewfit", -0.25)
    creating = live / m.key / "seed7"
    creating.mkdir()
    shutil.copy(live / m.key / "seed0" / runs.CONFIG, creating / runs.CONFIG)  # config written, no metrics yet
    empty = live / m.key / "seed8"
    shutil.copytree(creating, empty)
    header = (live / m.key / "seed0" / runs.METRICS).read_text().splitlines()[0]
    (empty / runs.METRICS).write_text(header + "\n")  # header, no row
    cut_config = live / m.key / "seed9"
    cut_config.mkdir()
    (cut_config / runs.CONFIG).write_text((creating / runs.CONFIG).read_text()[:50])
    (cut_config / runs.METRICS).write_text(header + "\n")
    writing = live / m.key / "seed1" / runs.METRICS
    full_rows = runs.read_metrics(writing)
    with writing.open("a") as f:
        f.write("31,3100,31.0,0.4")  # epoch 31's row, cut short
    notes: list[str] = []
    data = analysis.find_runs([live], notes)
    assert len(data) == 6  # the 6 complete runs, all their complete rows
    seed1 = next(r for r in data if r.path == live / m.key / "seed1")
    assert len(seed1.epochs) == len(full_rows) == EPOCHS
    text = "\n".join(notes)
    assert f"{creating}: skipped, no metrics.csv yet" in text
    assert f"{empty}: skipped, no epoch logged yet" in text
    assert f"{cut_config}: skipped" in text
    assert f"{live / m.key / 'seed1'}: left out its last row of metrics.csv, still being written" in text
    cli = [sys.executable, "-m", "grimgep.cli"]
    r = subprocess.run([*cli, "table", str(live), "--format", "markdown"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Skew-Fit" in r.stdout and "grimgep table: " in r.stderr and "no epoch logged yet" in r.stderr
    r = subprocess.run([*cli, "plot", str(live), "--out", str(tmp_path / "fig")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "fig" / "performance.png").exists() and "left out its last row" in r.stderr
    run = tmp_path / "grim"
    run.mkdir()
    record = {"epoch": 1, "categories": list(CATS), "alp": [0.1], "probs": [1.0], "sizes": [4]}
    record["composition"] = [[0.25, 0.25, 0.25, 0.25]]
    runs.JsonLog(run / runs.CLUSTERS).write(record)
    with (run / runs.CLUSTERS).open("a") as f:
        f.write('{"epoch": 2, "categ')  # epoch 2's line, cut short
    r = subprocess.run([*cli, "bandit", str(run)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (run / "bandit.png").exists() and "left out its last line, still being written" in r.stderr


def _perf_report():
    from grimgep.suite import report

    return report


def test_the_report_tests_ablations_against_their_reference_and_the_unwrapped_sampler() -> None:
    """GRIM-X has one p (against X); GRIM-UNI-X and the fair start have two: against GRIM-X, then X."""
    from grimgep.suite import report

    cb, grim = Method("countbased", -1.0), Method("grim-countbased", -1.0)
    uni, fair = Method("grim-countbased", -1.0, "uni"), Method("grim-countbased", -1.0, fair_start=2)
    values = {cb: [0.1, 0.2, 0.3], grim: [0.5, 0.6, 0.7], uni: [0.2, 0.3, 0.5], fair: [0.6, 0.8, 0.9]}
    per_run = {m: [{"perf": v} for v in vs] for m, vs in values.items()}
    row = report.summary_lines(per_run, [("perf", "F1")])[2].split(" | ")[1:]

    def p(a, b) -> str:
        return report.fmt_p(float(stats.ttest_ind(values[a], values[b], equal_var=False).pvalue))

    assert row[0] == "0.200 ± 0.100"
    assert row[1] == f"0.600 ± 0.100 (p {p(grim, cb)})"
    assert row[2] == f"0.333 ± 0.153 (p {p(uni, grim)}; p {p(uni, cb)} against CountBased (α=-1))"
    assert row[3].rstrip(" |") == f"0.767 ± 0.153 (p {p(fair, grim)}; p {p(fair, cb)} against CountBased (α=-1))"
    del per_run[grim]  # no reference among the runs: the unwrapped sampler's p only
    assert (
        report.summary_lines(per_run, [("perf", "F1")])[2]
        .split(" | ")[2]
        .endswith(f"(p {p(uni, cb)} against CountBased (α=-1))")
    )


def test_the_report_header_counts_one_seed_in_the_singular() -> None:
    """A method with one run so far is headed "(1 seed)", one with three "(3 seeds)"."""
    from grimgep.suite import report

    cb, fair = Method("countbased", -1.0), Method("grim-countbased", -1.0, fair_start=2)
    per_run = {cb: [{"perf": v} for v in (0.1, 0.2, 0.3)], fair: [{"perf": 0.25}]}
    header = report.summary_lines(per_run, [("perf", "F1")])[0]
    assert header == f"| measure | {cb.label} (3 seeds) | {fair.label} (1 seed) |"


def test_perf_report_statements_match_the_logged_curves(sweep_dir, tmp_path) -> None:
    """grimgep report (grimgep.suite.report): the windows' shares, the last epoch's performance and the Welch p
    against the reference, computed by hand from the curves the fixture wrote."""
    root, truth = sweep_dir
    text = _perf_report().report([root], None, 10)  # PlaygroundRGB: start room `start`
    gs, base = Method("grim-skewfit", -0.25), Method("skewfit", -0.25)
    for (m, seed), (perf, tv) in truth.items():
        outside = 1.0 - (1.0 - tv) / 3  # the fixture's goal_room_start is (1 - tv) / 3
        evals = perf[4::5]  # (6,) the fixture evaluates every 5 epochs; recent: the last 10 of them, all 6
        cells = [tv.mean(), tv[-10:].mean(), outside.mean(), outside[-10:].mean(), perf[EPOCHS - 1], evals.mean()]
        cells += [evals.max(), 1.0 - perf[EPOCHS - 1], (1.0 - evals).mean(), (1.0 - evals).max()]  # both test sets
        assert f"| {m.key} | {seed} | {EPOCHS} | " + " | ".join(f"{v:.3f}" for v in cells) in text
    tv_all = {m: np.array([truth[(m, s)][1].mean() for s in range(3)]) for m in (gs, base)}
    p = stats.ttest_ind(tv_all[gs], tv_all[base], equal_var=False).pvalue
    cell = f"{tv_all[gs].mean():.3f} ± {tv_all[gs].std(ddof=1):.3f} (p {p:.2g}"
    assert f"| goals with the active TV, epochs 1-{EPOCHS} | " in text and cell in text
    start = {m: np.array([1.0 - truth[(m, s)][0][EPOCHS - 1] for s in range(3)]) for m in (gs, base)}
    p = stats.ttest_ind(start[gs], start[base], equal_var=False).pvalue
    cell = f"{start[gs].mean():.3f} ± {start[gs].std(ddof=1):.3f} (p {p:.2g}"
    assert f"| performance (start), epoch {EPOCHS} | " in text and cell in text
    lo, hi = analysis.stratified_bootstrap_ci(start[gs], np.random.default_rng(0))
    assert f"IQM {float(analysis.iqm(start[gs])):.3f} [{lo:.3f}, {hi:.3f}]" in text.split("performance (start) at")[1]
    # the mean of the last 3 evaluations (every 5 epochs in the fixture)
    text = _perf_report().report([root], None, 10, recent=3)
    recent = {m: np.array([truth[(m, s)][0][4::5][-3:].mean() for s in range(3)]) for m in (gs, base)}
    p = stats.ttest_ind(recent[gs], recent[base], equal_var=False).pvalue
    cell = f"{recent[gs].mean():.3f} ± {recent[gs].std(ddof=1):.3f} (p {p:.2g}"
    row = next(x for x in text.splitlines() if "the last 3 evaluations' mean to epoch" in x)
    assert row.startswith("| performance (object),") and cell in row
    with pytest.raises(ValueError, match="--recent must be > 0"):
        _perf_report().report([root], None, 10, recent=0)
    with pytest.raises(ValueError, match="logs no goal_room_office"):
        _perf_report().report([root], "office", 10)
    # --room object: the share of goals in the object room, (1 - tv) / 3 in the fixture
    text = _perf_report().report([root], None, 10, ("object",))
    obj = {m: np.array([(1.0 - truth[(m, s)][1]) / 3 for s in range(3)]) for m in (gs, base)}
    p = stats.ttest_ind(obj[gs][:, -10:].mean(1), obj[base][:, -10:].mean(1), equal_var=False).pvalue
    cell = f"{obj[gs][:, -10:].mean(1).mean():.3f} ± {obj[gs][:, -10:].mean(1).std(ddof=1):.3f} (p {p:.2g}"
    assert "| goals in the object room, last 10 epochs | " in text and cell in text
    with pytest.raises(ValueError, match="give --room one of them"):
        _perf_report().report([root], None, 10, ("office",))


def test_buffer_rooms_summary_by_hand() -> None:
    """grimgep rooms: 3 episodes of 4 states; rooms 0 (start), 1, 2."""
    from grimgep.suite import rooms as rooms_mod

    rooms = np.array([0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 2, 2])
    s = rooms_mod.summary(rooms, 3, ("a", "b", "c"))
    assert s.start_room == "a" and s.states == 12 and s.episodes == 3
    assert s.share == pytest.approx({"a": 8 / 12, "b": 2 / 12, "c": 2 / 12})
    assert s.episodes_leaving == pytest.approx(2 / 3)  # episodes 2 and 3 leave room a
    assert s.reaching == {}
    assert rooms_mod.summary(rooms, 3, ("a", "b", "c"), ("c", "b")).reaching == pytest.approx({"c": 1 / 3, "b": 1 / 3})
    with pytest.raises(ValueError, match="no room d"):
        rooms_mod.summary(rooms, 3, ("a", "b", "c"), ("d",))


def test_perf_report_finds_the_clusters_outside_the_start_room(tmp_path) -> None:
    m = Method("grim-skewfit", -0.25)
    run = tmp_path / m.key / "seed0"
    write_run(run, m, 0, np.full(4, 0.5), np.full(4, 0.1))
    recs = [  # rooms (start, object, tv); cluster 1 of epoch 2 lies 75% in the object room
        {"epoch": 1, "rooms": ["start", "object", "tv"], "room_composition": [[1, 0, 0], [0.6, 0.4, 0]],
         "sizes": [5, 7], "probs": [0.5, 0.5], "alp": [0.0, 0.0]},
        {"epoch": 2, "rooms": ["start", "object", "tv"], "room_composition": [[1, 0, 0], [0.25, 0.75, 0]],
         "sizes": [5, 7], "probs": [0.9, 0.1], "alp": [0.2, 0.0]},
    ]  # fmt: skip
    (run / runs.CLUSTERS).write_text("".join(json.dumps(r) + "\n" for r in recs))
    groups = analysis.group_by_method(analysis.find_runs([tmp_path]))
    lines = _perf_report().outside_clusters(groups, "start")
    # lines without history lengths or exploration goals (older runs): nothing to count the new clusters by
    assert lines[-1] == "| grim-skewfit-a0.25 | 0 | 1 of 2 | 2 | 7 to 7 | 0.100 to 0.100 | 0 | - | 0 | - | - |"
    lines = _perf_report().room_clusters(groups, "start")  # most states *in* start: cluster 0 both epochs, 1 in epoch 1
    # summed probability: (0.5 + 0.5) / 2 and 0.9; share of clusters 2/2 and 1/2; of states 12/12 and 5/12
    assert lines[-1] == (
        f"| grim-skewfit-a0.25 | 0 | 2 of 2 | 1 | 5 to 7 | 0.500 to 0.900 | 0.950 | 0.750 | {(1 + 5 / 12) / 2:.3f} "
        "| 0 | - | - |"
    )


def test_perf_report_counts_whether_the_clusters_outside_last_and_are_drawn(tmp_path) -> None:
    """The out-of-room clusters' last two columns, by hand: epochs 2, 3 and 4 have one (3 follows 2, 4 follows 3);
    of the not-yet-estimable ones (history < 2 epochs) with a next record, epoch 2's cluster 1
    (history 0) is among epoch 3's exploration goals, epoch 3's cluster 0 (history 1) is not among
    epoch 4's, epoch 3's cluster 1 (history 2) is estimable, and epoch 4 has no next record."""
    m = Method("grim-countbased", -1.0, fair_start=2)
    run = tmp_path / m.key / "seed0"
    write_run(run, m, 0, np.full(4, 0.5), np.full(4, 0.1))
    rooms, base = ["start", "object"], {"probs": [0.5, 0.5], "alp": [0.0, 0.0], "sizes": [5, 7]}
    recs = [
        {"epoch": 1, "rooms": rooms, "room_composition": [[1, 0], [1, 0]], "history_lengths": [3, 3], **base},
        {"epoch": 2, "rooms": rooms, "room_composition": [[1, 0], [0, 1]], "history_lengths": [3, 0],
         "exploration_clusters": [0, 0], **base},
        {"epoch": 3, "rooms": rooms, "room_composition": [[0, 1], [0.2, 0.8]], "history_lengths": [1, 2],
         "exploration_clusters": [1, 0], **base},
        {"epoch": 4, "rooms": rooms, "room_composition": [[1, 0], [0, 1]], "history_lengths": [3, 1],
         "exploration_clusters": [1, 1], **base},
    ]  # fmt: skip
    (run / runs.CLUSTERS).write_text("".join(json.dumps(r) + "\n" for r in recs))
    groups = analysis.group_by_method(analysis.find_runs([tmp_path]))
    line = _perf_report().outside_clusters(groups, "start")[-1]
    assert line == f"| {m.key} | 0 | 3 of 4 | 2 | 5 to 7 | 0.500 to 0.500 | 2 | 1 of 2 | 0 | - | - |"


def test_cluster_sides_by_hand() -> None:
    """A cluster none of whose states is in the composition sample (a row of zeros) is of unknown
    room, not outside; a tie at exactly half is neither side; rooms (start, object, tv)."""
    comp = [[0, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0.3, 0.2, 0.5], [0.5001, 0.4999, 0], [0.4999, 0, 0.5001]]
    side = _perf_report().cluster_sides(np.array(comp), 0)
    r = _perf_report()
    assert side.tolist() == [r.UNKNOWN, r.INSIDE, r.TIED, r.OUTSIDE, r.INSIDE, r.OUTSIDE]
    # against the object room: the zero row is still unknown; every other cluster has < 0.5 there, tie included
    against_object = r.cluster_sides(np.array(comp), 1).tolist()
    assert against_object == [r.UNKNOWN, r.OUTSIDE, r.TIED, r.OUTSIDE, r.OUTSIDE, r.OUTSIDE]


def test_perf_report_counts_clusters_of_unknown_room_apart(tmp_path) -> None:
    """Epoch 1: cluster 0 has no sampled state (unknown), 1 lies in start, 2 is tied, 3 lies 70% outside;
    epoch 2: clusters 0 and 1 unknown, 2 and 3 in start. Outside: one cluster, epoch 1 only (size 4);
    unknown: 1 and 2 clusters in epochs 1 and 2, of sizes 1, then 1 and 2.
    In start: epochs 1 (cluster 1) and 2 (clusters 2 and 3). Epoch 1's unknown cluster 0 (history 0) is
    among epoch 2's exploration goals; epoch 1's outside cluster 3 is estimable (history 5)."""
    m = Method("grim-countbased", -1.0)
    run = tmp_path / m.key / "seed0"
    write_run(run, m, 0, np.full(2, 0.5), np.full(2, 0.1))
    rooms = ["start", "object"]
    recs = [
        {"epoch": 1, "rooms": rooms, "room_composition": [[0, 0], [1, 0], [0.5, 0.5], [0.3, 0.7]],
         "sizes": [1, 2, 3, 4], "probs": [0.4, 0.3, 0.2, 0.1], "alp": [0, 0, 0, 0], "history_lengths": [0, 5, 5, 5]},
        {"epoch": 2, "rooms": rooms, "room_composition": [[0, 0], [0, 0], [0.9, 0.1], [0.6, 0.4]],
         "sizes": [1, 2, 3, 4], "probs": [0.4, 0.3, 0.2, 0.1], "alp": [0, 0, 0, 0], "history_lengths": [1, 1, 5, 5],
         "exploration_clusters": [0, 2]},
    ]  # fmt: skip
    (run / runs.CLUSTERS).write_text("".join(json.dumps(r) + "\n" for r in recs))
    records = runs.read_cluster_records(run / runs.CLUSTERS)[0]
    out = _perf_report().room_cluster_counts(records, "start", outside=True)
    assert (out.epochs, out.sizes, out.probs) == ([1], [4], [0.1])
    assert out.unknown == [1, 2] and out.unknown_sizes == [1, 1, 2]
    assert out.mass == pytest.approx([0.1, 0.0]) and out.n_share == pytest.approx([0.4, 0.0])
    inside = _perf_report().room_cluster_counts(records, "start")
    assert (inside.epochs, inside.sizes) == ([1, 2], [2, 3, 4])
    assert inside.mass == pytest.approx([0.3, 0.3]) and inside.k_share == pytest.approx([0.25, 0.5])
    groups = analysis.group_by_method(analysis.find_runs([tmp_path]))
    line = _perf_report().outside_clusters(groups, "start")[-1]
    assert line == f"| {m.key} | 0 | 1 of 2 | 1 | 4 to 4 | 0.100 to 0.100 | 0 | - | 2 | 1 to 2 | 1 of 1 |"


def test_finer_measures_and_floors_in_the_table(tmp_path):
    """The table's second part: each finer column at the epoch over seeds, Welch p against the
    reference; the floors of the 3D test set beside it, for runs of the env they were computed on."""
    from grimgep.envs.explore3d_floors import load_floors

    cb, grim = Method("countbased", -1.0), Method("grim-countbased", -1.0)
    at = {  # (method, seed) -> the values at epoch 10
        (cb, 0): (0.2, 0.1, 3.0, 0.01),
        (cb, 1): (0.4, 0.3, 2.0, 0.03),
        (cb, 2): (0.3, 0.2, 2.5, 0.02),
        (grim, 0): (0.5, 0.6, 1.0, 0.20),
        (grim, 1): (0.7, 0.4, 1.5, 0.10),
        (grim, 2): (0.6, 0.5, 0.5, 0.30),
    }
    names = ("eval_objects_room_gallery", "eval_objects_in_goal_room", "eval_objects_distance", "stored_outside_start")
    for (m, seed), vals in at.items():
        extra = {n: np.full(10, v) for n, v in zip(names, vals)}
        write_run(
            tmp_path / m.key / f"seed{seed}",
            m,
            seed,
            np.zeros(10),
            np.zeros(10),
            extra=extra,
            env_id="grimgep/Explore3D-v1",
            test_sets=("objects",),
        )
    groups = analysis.group_by_method(analysis.find_runs([tmp_path]))
    columns = analysis.measure_columns(groups, "objects")
    assert columns == list(names)  # rooms, then the outcomes, then where the agent went
    rows = {r.method: r for r in analysis.measure_rows(groups, 10, columns)}
    for i, n in enumerate(names):
        a = np.array([at[(grim, s)][i] for s in range(3)])
        b = np.array([at[(cb, s)][i] for s in range(3)])
        np.testing.assert_allclose(rows[grim].values[n], a)
        assert rows[grim].p[n] == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
        assert math.isnan(rows[cb].p[n])
    lines = _perf_report().per_seed_measure_lines(groups, 10, "objects")  # the report's per-run table
    assert lines[3] == "| method | seed | room_gallery | in_goal_room | distance | stored_outside_start |"
    assert "| grim-countbased-a1 | 1 | 0.700 | 0.400 | 1.50 | 0.100 |" in lines
    assert "| countbased-a1 | 2 | 0.300 | 0.200 | 2.50 | 0.020 |" in lines and len(lines) == 5 + 6
    md = analysis.measures_markdown(list(rows.values()), 10)
    line = next(x for x in md.splitlines() if x.startswith("| GRIM-CountBased"))
    assert "0.600 ± 0.100" in line and "1.00 ± 0.50" in line  # the gallery score; the distance in 2 digits
    floors = analysis.floors_for(groups, "objects")
    assert floors == load_floors()
    text = analysis.floors_markdown(floors)
    assert f"{floors.floors['best_single_pose']:.3f}" in text and f"{floors.floors['best_in_tv_room']:.3f}" in text
    # 6 of the 20 goals lie in the TV room (3 + 3 in the test set's order): never leaving it ends 0.30 there
    assert floors.in_start_room_share == pytest.approx(6 / 20) and "ends 0.30 of the test episodes" in text
    assert analysis.floors_for(groups, "other") is None  # another test set: not these floors
    from grimgep.suite import plots

    written = plots.plot_all(groups, tmp_path / "fig", window=1)
    assert tmp_path / "fig" / "measures.png" in written
    figs = {}  # the measures figure of the 3D test set by its content: a panel per column, the seeds' means
    save = plots.save
    plots.save = lambda fig, out, stem, overwrite: figs.setdefault(stem, fig) and [out / stem]
    try:
        colors = plots._colors(groups)
        plots.measures_figure(groups, "objects", floors, tmp_path / "fig2", 1, 0.05, colors, "mean", False)
    finally:
        plots.save = save
    axes = [ax for ax in figs["measures"].axes if ax.get_title()]
    assert [ax.get_title() for ax in axes] == [n.removeprefix("eval_") for n in names]
    for i, ax in enumerate(axes):  # each method's line first (in the groups' order), the floors' lines after
        for m, line in zip(groups, ax.get_lines()[: len(groups)], strict=True):
            np.testing.assert_allclose(line.get_ydata(), np.mean([at[(m, s)][i] for s in range(3)]))
    gallery = axes[0].get_lines()[len(groups) :]  # the floors of the Gallery's goals, dashed
    assert [line.get_ydata()[0] for line in gallery] == [floors.floor(f, "gallery") for f, _ in plots.FLOOR_LINES]
    # a 2D sweep has no floors and no finer columns but where the agent went
    two_d = tmp_path / "2d"
    write_run(two_d / cb.key / "seed0", cb, 0, np.zeros(10), np.zeros(10), extra={"stored_outside_start": np.ones(10)})
    groups_2d = analysis.group_by_method(analysis.find_runs([two_d]))
    assert analysis.floors_for(groups_2d, "object") is None
    assert analysis.measure_columns(groups_2d, "object") == ["stored_outside_start"]


def test_the_report_gives_a_probe_without_goal_rooms_no_room_measures(tmp_path) -> None:
    """A probe's goals are the env's, not stored states: '-' where the others have their goal rooms."""
    rig, probe = Method("onlinerig"), Method("onlinerig", probe=True)
    tv = np.full(EPOCHS, 0.4)  # goal_room_start = (1 - 0.4) / 3 = 0.2: 0.8 of the goals outside it
    for m, rooms in ((rig, True), (probe, False)):
        for seed in range(2):
            write_run(tmp_path / ("probe" if m.probe else "rig") / f"seed{seed}", m, seed,
                      np.full(EPOCHS, 0.5), tv, rooms=rooms)  # fmt: skip
    text = _perf_report().report([tmp_path], "start", last=5)
    line = next(x for x in text.splitlines() if x.startswith("| goals outside the start room (start), epochs 1-30"))
    assert line.split(" | ")[1:] == ["0.800 ± 0.000", "- |"]
    assert "| onlinerig | 1 | 30 |" in text and "| onlinerig (probe) | 1 | 30 |" in text  # per-run rows apart
    with pytest.raises(ValueError, match="logs no goal_room_gallery"):  # a method's run still must log its rooms
        _perf_report().report([tmp_path / "rig"], "gallery", last=5)


def test_report_subcommand_prints_writes_and_refuses(sweep_dir, tmp_path, capsys) -> None:
    from grimgep import cli

    root, _ = sweep_dir
    cli.main(["report", str(root), "--out", str(tmp_path / "o")])
    assert "| measure |" in capsys.readouterr().out and (tmp_path / "o" / "statements.md").exists()
    with pytest.raises(SystemExit, match="grimgep report: error: .*statements.md exists; pass --overwrite"):
        cli.main(["report", str(root), "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="grimgep report: error: --last must be > 0, got 0"):
        cli.main(["report", str(root), "--last", "0"])


def test_figures_draw_what_the_runs_logged(sweep_dir, tmp_path, monkeypatch) -> None:
    """plot_all's figures by their content, not their files: with no smoothing, each performance
    panel's line per method is the seeds' mean at the evaluation epochs, and the TV panel's is
    100 x the mean TV share; every panel names its column, every method is in the legend."""
    from grimgep.suite import plots

    root, truth = sweep_dir
    figs = {}
    monkeypatch.setattr(plots, "save", lambda fig, out, stem, overwrite: figs.setdefault(stem, fig) and [out / stem])
    groups = analysis.group_by_method(analysis.find_runs([root]))
    plots.plot_all(groups, tmp_path, window=1)
    assert set(figs) == {"performance", "categories", "rooms"}
    perf, tv = figs["performance"].axes[0], figs["performance"].axes[2]
    assert perf.get_title() == "test performance (object)" and tv.get_title() == "sampled goals showing the active TV"
    evals = np.arange(5, EPOCHS + 1, 5)
    for m, line in zip(groups, perf.get_lines(), strict=True):
        want = np.mean([truth[(m, s)][0][evals - 1] for s in range(3)], axis=0)
        np.testing.assert_array_equal(line.get_xdata(), evals)
        np.testing.assert_allclose(line.get_ydata(), want)
    for m, line in zip(groups, tv.get_lines(), strict=True):
        np.testing.assert_allclose(line.get_ydata(), 100 * np.mean([truth[(m, s)][1] for s in range(3)], axis=0))
    legend = [t.get_text() for t in figs["performance"].legends[0].get_texts()]
    assert legend == [f"{m.label} (3)" for m in groups]
    titles = [ax.get_title() for ax in figs["categories"].axes if ax.get_visible() and ax.get_title()]
    assert titles == [f"goals: {c}" for c in CATS]


def test_bandit_figure_draws_a_dot_per_cluster_and_the_summed_probability(tmp_path, monkeypatch) -> None:
    """Epoch 1 has 3 clusters, epoch 2 one: 4 dots in each of the ALP and probability panels, at the
    logged values; the stacked panel sums the probabilities by majority category (hand values)."""
    from grimgep.suite import plots

    run = tmp_path / "run"
    run.mkdir()
    log = runs.JsonLog(run / runs.CLUSTERS)
    log.write({"epoch": 1, "categories": list(CATS), "alp": [0.0, 0.5, 0.1], "probs": [0.6, 0.3, 0.1],
               "sizes": [10, 5, 5], "composition": [[0, 0, 0.1, 0.9], [1, 0, 0, 0], [0, 0.2, 0.2, 0.6]]})  # fmt: skip
    log.write({"epoch": 2, "categories": list(CATS), "alp": [0.2], "probs": [1.0], "sizes": [20],
               "composition": [[0.2, 0.5, 0.1, 0.2]]})  # fmt: skip
    figs = {}
    monkeypatch.setattr(plots, "save", lambda fig, out, stem, overwrite: figs.setdefault(stem, fig) and [out / stem])
    plots.bandit_figure(run, tmp_path / "fig")
    alp_ax, prob_ax, stack_ax = figs["bandit"].axes[:3]
    dots = lambda ax: np.concatenate([c.get_offsets() for c in ax.collections])  # noqa: E731
    np.testing.assert_allclose(dots(alp_ax), [[1, 0.0], [1, 0.5], [1, 0.1], [2, 0.2]])
    np.testing.assert_allclose(dots(prob_ax), [[1, 0.6], [1, 0.3], [1, 0.1], [2, 1.0]])
    # stacked: tv_on 0.6 + 0.1 at epoch 1 and 0 at 2; start 0.3 then 0; object 0 then 1.0 (the layers' tops)
    tops = [poly.get_paths()[0].vertices[:, 1].max() for poly in stack_ax.collections]
    assert tops == pytest.approx([0.3, 1.0, 1.0])  # start, object, then tv_on stacked on them
