"""grimgep's IQM and stratified-bootstrap interval against rliable's, on the same score matrices.

    python dev/rliable_check.py reference REF.json   # in an environment with rliable
    .venv/bin/python dev/rliable_check.py compare REF.json

rliable is not a dependency of grimgep: release 1.2.0 pulls arch, statsmodels, pandas and
seaborn, and with pandas 3 its ``arch`` fails to import (``deprecate_kwarg() missing 1 required
positional argument``; it imports with ``pandas<3``). So the check runs in two environments:
``reference`` computes rliable's values, ``compare`` grimgep's, for random (runs x tasks) score
matrices of the sizes the experiments have:

* the IQM: ``grimgep.suite.analysis.iqm`` against ``rliable.metrics.aggregate_iqm`` (equal to
  float precision);
* the 95% interval: ``grimgep.suite.analysis.stratified_bootstrap_ci`` against
  ``rliable.library.get_interval_estimates`` (``StratifiedBootstrap``, percentile interval), both
  with 20,000 repetitions. The two draw different resamples, so they agree to Monte Carlo error
  only: the printed differences are that error.
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np

REPS = 20_000
SHAPES = [(5, 1), (10, 1), (15, 1), (5, 3)]  # (runs, tasks): seeds of one method; 3 tasks


def scores_of(k: int, runs: int, tasks: int) -> np.ndarray:
    return np.random.default_rng(k).beta(2, 5, (runs, tasks))  # success rates in [0, 1]


def reference(out: pathlib.Path) -> None:
    from rliable import library as rly
    from rliable import metrics

    ref = []
    for k, (runs, tasks) in enumerate(SHAPES):
        scores = scores_of(k, runs, tasks)
        np.random.seed(200 + k)  # rliable draws from numpy's global generator

        def iqm(x):
            return np.array([metrics.aggregate_iqm(x)])

        _, ci = rly.get_interval_estimates({"m": scores}, iqm, reps=REPS)
        ref.append({"iqm": float(metrics.aggregate_iqm(scores)), "ci": [float(v) for v in ci["m"][:, 0]]})
    out.write_text(json.dumps({"reps": REPS, "shapes": SHAPES, "rliable": ref}, indent=1))
    print(f"wrote {out}")


def compare(path: pathlib.Path) -> int:
    from grimgep.suite import analysis

    ref = json.loads(path.read_text())
    worst_iqm = worst_ci = 0.0
    for k, ((runs, tasks), r) in enumerate(zip(ref["shapes"], ref["rliable"], strict=True)):
        scores = scores_of(k, runs, tasks)
        ours = float(analysis.iqm(scores.reshape(-1)))
        lo, hi = analysis.stratified_bootstrap_ci(scores, np.random.default_rng(100 + k), ref["reps"])
        d_ci = max(abs(lo - r["ci"][0]), abs(hi - r["ci"][1]))
        worst_iqm, worst_ci = max(worst_iqm, abs(ours - r["iqm"])), max(worst_ci, d_ci)
        print(
            f"runs {runs:2d} x tasks {tasks}: IQM {ours:.4f} (rliable {r['iqm']:.4f}); 95% CI [{lo:.4f}, {hi:.4f}] "
            f"(rliable [{r['ci'][0]:.4f}, {r['ci'][1]:.4f}]), largest end difference {d_ci:.4f}"
        )
    reps = ref["reps"]
    print(f"largest IQM difference {worst_iqm:.1e}; largest interval-end difference {worst_ci:.4f} ({reps} reps)")
    return 0 if worst_iqm < 1e-9 else 1


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("reference", "compare"):
        sys.exit(__doc__.split("\n\n")[1])
    if sys.argv[1] == "reference":
        reference(pathlib.Path(sys.argv[2]))
    else:
        sys.exit(compare(pathlib.Path(sys.argv[2])))
