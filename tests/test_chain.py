"""`grimgep chain`: each link by hand, on hand-built records and run folders."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_analysis import write_run

from grimgep.grim.records import ClusterRecord
from grimgep.suite import analysis, chain
from grimgep.suite.experiments import Method
from grimgep.training import runs

ROOMS = ["start", "object", "tv"]


def record(**fields) -> ClusterRecord:
    base = {"epoch": 1, "alp": [0.0] * 3, "probs": [0.5, 0.3, 0.2], "sizes": [10, 20, 30], "rooms": ROOMS}
    return ClusterRecord.from_json(base | fields)


def test_cluster_rooms_exact_and_from_the_sample() -> None:
    exact = chain.cluster_rooms(record(room_counts=[[10, 0, 0], [5, 15, 0], [0, 10, 20]]), "start")
    assert exact.exact and exact.out.tolist() == [0, 15, 30] and exact.known.all()
    assert exact.share.tolist() == [0.0, 0.75, 1.0] and exact.majority.tolist() == [False, True, True]
    # the sample's shares times the sizes; cluster 0 has no sampled state: unknown, left out
    sample = chain.cluster_rooms(record(room_composition=[[0, 0, 0], [0.5, 0.5, 0], [0.1, 0.2, 0.7]]), "start")
    assert not sample.exact and sample.known.tolist() == [False, True, True]
    np.testing.assert_allclose(sample.out, [0, 10, 27])
    assert sample.majority.tolist() == [False, False, True]  # a tie at 0.5 is not a majority
    assert chain.cluster_rooms(record(), "start") is None  # a line without rooms


def test_cluster_links_by_hand() -> None:
    """Clusters (exact): 0 all home, 1 three quarters outside, 2 all outside but TV (tv_on 0.9).
    Out-of-room states 0 + 15 + 30 = 45, all in majority-outside clusters; the bandit's
    0.5 * 0 + 0.3 * 0.75 + 0.2 * 1 = 0.425 against the clustered states' 45 / 60 = 0.75."""
    rec = record(
        room_counts=[[10, 0, 0], [5, 15, 0], [0, 10, 20]],
        alp_paper=[0.1, 0.4, 0.2],
        alp_shuffled=[0.05, 0.1, 0.3],
        history_lengths=[5, 1, 5],  # cluster 1's ALP is not estimable yet
        tv_on_fraction=[0.0, 0.1, 0.9],
    )
    x = chain.cluster_links(rec, "start")
    assert x.held == 1.0 and x.top == 1.0 and x.majority == 2 and x.exact
    assert x.weighted == pytest.approx(0.425) and x.clustered == pytest.approx(0.75)
    assert x.alp == {"tv": [(0.2, 0.3)], "start": [(0.1, 0.05)], "outside": []}
    # from the sample: cluster 0 unknown, so the bandit's weight is renormalised over 1 and 2
    rec = record(room_composition=[[0, 0, 0], [0.8, 0.2, 0], [0.2, 0.8, 0]])
    x = chain.cluster_links(rec, "start")
    # out: 20 * 0.2 = 4 (cluster 1), 30 * 0.8 = 24 (cluster 2, majority outside): held 24 / 28
    assert x.held == pytest.approx(24 / 28) and x.top == pytest.approx(0.8) and x.majority == 1 and not x.exact
    assert x.weighted == pytest.approx((0.3 * 0.2 + 0.2 * 0.8) / 0.5) and x.clustered == pytest.approx(28 / 50)
    assert x.alp == {"tv": [], "start": [], "outside": []}  # no ALP fields logged


def test_reaching_from_aggregates_by_hand() -> None:
    """Epochs of 10 episodes: 0 and 1 have no goal outside (1 and 3 of 10 left: P_in = 0.2); epoch 2 has
    5 goals outside and 4 episodes left: 4 - 0.2 * 5 = 3 of the 5 outside goals left, P_out = 0.6."""
    left, out = np.array([0.1, 0.3, 0.4]), np.array([0.0, 0.0, 0.5])
    assert chain.reaching_from_aggregates(left, out) == pytest.approx((0.6, 0.2))
    p_out, p_in = chain.reaching_from_aggregates(np.array([0.5, 0.5]), np.array([0.5, 1.0]))
    assert math.isnan(p_out) and math.isnan(p_in)  # no epoch with every goal home: nothing to say
    p_out, p_in = chain.reaching_from_aggregates(np.array([0.9, 0.0]), np.array([0.0, 0.5]))
    assert (p_out, p_in) == (0.0, 0.9)  # clipped: the outside goals cannot have left less than never


def test_pooled_weights_epochs_by_their_goals() -> None:
    share, weight = np.array([1.0, 0.0, np.nan]), np.array([0.3, 0.1, 0.0])
    assert chain.pooled(share, weight) == pytest.approx(0.75)
    assert math.isnan(chain.pooled(np.array([np.nan]), np.array([0.0])))


def test_chain_table_by_hand(tmp_path) -> None:
    """A GRIM run of 4 epochs, windows of 2: the metrics' links as window means, the records' links
    per epoch; the run logs the reaching columns, so they are pooled, not estimated."""
    m = Method("grim-countbased", -1.0)
    run = tmp_path / m.key / "seed0"
    extra = {
        "stored_outside_start": np.array([0.01, 0.03, 0.02, 0.02]),
        "left_start_goal_outside": np.array([np.nan, 1.0, 0.5, 0.0]),
        "left_start_goal_inside": np.array([0.1, 0.2, 0.0, 0.0]),
    }
    write_run(run, m, 0, np.full(4, 0.3), np.full(4, 0.1), extra=extra)
    # write_run's goal rooms: start (1 - tv) / 3 = 0.3, so goals outside 0.7 every epoch
    recs = [
        {"epoch": e, "rooms": ROOMS, "room_counts": [[10, 0, 0], [5, 15, 0], [0, 10, 20]] if e > 2 else
         [[10, 0, 0], [20, 0, 0], [30, 0, 0]], "sizes": [10, 20, 30], "probs": [0.5, 0.3, 0.2], "alp": [0, 0, 0]}
        for e in range(1, 5)
    ]  # fmt: skip
    (run / runs.CLUSTERS).write_text("".join(json.dumps(r) + "\n" for r in recs))
    r = analysis.find_runs([tmp_path])[0]
    links = chain.run_links(r, "start")
    first, second = (chain.chain_row(r, links, "start", a, b) for a, b in chain.windows(4, 2))
    assert (first.first, first.last, second.first, second.last) == (1, 2, 3, 4)
    assert first.supply == pytest.approx(0.02) and second.supply == pytest.approx(0.02)
    assert first.goals == pytest.approx(0.7) and not first.reach_estimated
    assert first.reach_out == pytest.approx(1.0) and first.reach_in == pytest.approx(0.15)  # epoch 1 has no value
    assert second.reach_out == pytest.approx(0.25) and second.reach_in == pytest.approx(0.0)
    assert math.isnan(first.held) and first.top == 0.0 and first.majority == 0.0  # nothing outside yet
    assert second.held == 1.0 and second.majority == 2.0 and second.rooms == "exact"
    assert second.weighted == pytest.approx(0.425) and second.ratio == pytest.approx(0.425 / 0.75)
    text = chain.chain([tmp_path], 2)
    assert (
        f"| {m.row_key} | 0 | 3-4 | 0.0200 | 1.000 | 1.000 | 2.00 | 0.4250 | 0.57 | 0.700 | 0.250 | 0.000 "
        "| - | - | - | exact |" in text
    )
    assert f"| {m.row_key} | 1 | 3-4 | 0.0200 |" in text  # the seeds' means: one seed here
    with pytest.raises(ValueError, match="--window must be > 0"):
        chain.chain([tmp_path], 0)


def test_chain_estimates_reaching_for_runs_that_did_not_log_it(tmp_path) -> None:
    """A CountBased run without the reaching columns: estimated from episodes_left_start and the goals'
    rooms (≈), and no cluster links."""
    m = Method("countbased", -1.0)
    run = tmp_path / m.key / "seed0"
    tv = np.array([0.7, 0.7, 0.1])  # goals outside (1 - (1 - tv) / 3): 0.9, 0.9, 0.7 ... none all home
    write_run(run, m, 0, np.full(3, 0.3), tv, extra={"episodes_left_start": np.array([0.2, 0.2, 0.2])})
    r = analysis.find_runs([tmp_path])[0]
    row = chain.chain_row(r, chain.run_links(r, "start"), "start", 1, 3)
    assert row.reach_estimated and math.isnan(row.reach_out) and row.rooms == "-" and math.isnan(row.held)
    assert "| - | - | - | - |" in chain.chain([tmp_path], 3)
