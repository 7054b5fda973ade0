"""The logs' composition sample (grimgep.training.record): keyed by state identity, so a uniform
subset each epoch that changes only where the ring buffer replaced states."""

from __future__ import annotations

import numpy as np

from grimgep.imgep.buffer import EpisodeBuffer
from grimgep.training.record import composition_sample, sample_keys, splitmix64

T, L = 4, 2
M64 = 2**64 - 1


def splitmix64_naive(x: int) -> int:
    """SplitMix64's output function on one Python int (the reference: Steele et al., 2014)."""
    z = (x + 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def fill(buf: EpisodeBuffer, n: int) -> None:
    obs = np.zeros((n, T + 1, 6, 6, 3), np.uint8)
    buf.add_episodes(obs, np.zeros((n, T, 3)), obs[:, 0], np.zeros((n, T + 1, L)), np.zeros((n, L)))


def identities(buf: EpisodeBuffer) -> np.ndarray:
    """(n_states,) which state ever stored each flat index holds, by replaying the ring naively."""
    ids = np.full(buf.capacity, -1)
    for g in range(buf.episodes_added):  # episode g went to slot g % max_episodes
        slot = g % buf.max_episodes
        ids[slot * (T + 1) : (slot + 1) * (T + 1)] = g * (T + 1) + np.arange(T + 1)
    return ids[: buf.n_states]


def test_splitmix64_matches_the_scalar_reference() -> None:
    xs = [0, 1, 2, 12345, 2**63, M64]
    assert splitmix64(np.array(xs, np.uint64)).tolist() == [splitmix64_naive(x) for x in xs]
    assert splitmix64_naive(0) == 0xE220A8397B1DCDAF  # the first output of SplitMix64 seeded 0


def test_episode_ids_follow_the_ring() -> None:
    buf = EpisodeBuffer(20, T, (6, 6, 3), 3, L)  # 3 slots of 5 states
    for n in (1, 1, 2, 3, 1):
        fill(buf, n)
        S = T + 1
        flat = np.arange(buf.n_states)
        np.testing.assert_array_equal(buf.episode_ids()[flat // S] * S + flat % S, identities(buf))


def test_the_sample_is_the_smallest_keys_among_the_candidates() -> None:
    buf = EpisodeBuffer(200, T, (6, 6, 3), 3, L)  # 40 slots, 160 candidates (t = 1..4) when full
    fill(buf, 5)
    cand = np.flatnonzero(buf.goal_candidates[: buf.n_states])
    np.testing.assert_array_equal(composition_sample(buf, 7, 50), cand)  # 20 candidates <= 50: all
    previous = None
    for _ in range(12):  # fill, then overwrite the ring
        fill(buf, 7)
        cand = np.flatnonzero(buf.goal_candidates[: buf.n_states])
        keys = {int(i): int(sample_keys(7, identities(buf)[[i]])[0]) for i in cand}
        naive = sorted(sorted(cand, key=keys.get)[:50])
        got = composition_sample(buf, 7, 50)
        np.testing.assert_array_equal(got, naive)
        if previous is not None:  # what needs rendering: at most one state per replaced candidate
            kept = set(identities(buf)[got]) & set(previous)  # (a new state, or an old one taking an
            assert len(kept) >= 50 - 7 * T  # evicted member's place when the largest key rises)
        previous = identities(buf)[got]
    assert not np.array_equal(composition_sample(buf, 7, 50), composition_sample(buf, 8, 50))  # seeded


def test_each_state_is_equally_likely_over_seeds() -> None:
    """Marginally a uniform 40-subset of 160 candidates: over 2,000 seeds each candidate is drawn
    with probability 1/4, so its count is 500 ± 19.4 (binomial std); all within 5 std."""
    buf = EpisodeBuffer(200, T, (6, 6, 3), 3, L)
    fill(buf, 40)
    counts = np.zeros(buf.n_states)
    for seed in range(2000):
        counts[composition_sample(buf, seed, 40)] += 1
    cand = buf.goal_candidates[: buf.n_states]
    assert counts[~cand].sum() == 0
    assert np.abs(counts[cand] - 500).max() < 5 * np.sqrt(2000 * 0.25 * 0.75)


def test_a_restored_buffer_draws_the_same_sample() -> None:
    buf = EpisodeBuffer(200, T, (6, 6, 3), 3, L)
    fill(buf, 55)
    other = EpisodeBuffer(200, T, (6, 6, 3), 3, L)
    other.load_state_dict(buf.state_dict())
    np.testing.assert_array_equal(composition_sample(other, 3, 30), composition_sample(buf, 3, 30))
