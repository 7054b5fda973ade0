import numpy as np
import pytest

from grimgep.grim import alp as A
from grimgep.grim import bandit as B
from grimgep.grim.config import ClusterSampling
from grimgep.suite.synthetic import simulate


def test_alp_of_history_hand_computed():
    assert A.alp_of_history([1, 2, 3, 4]) == pytest.approx(2.0)  # |1.5 - 3.5|
    assert A.alp_of_history([1, 2, 10, 3, 5]) == pytest.approx(2.5)  # odd: middle 10 left out, |1.5 - 4|
    assert A.alp_of_history([1, 3]) == pytest.approx(2.0)
    assert A.alp_of_history([4, 3, 2, 1]) == pytest.approx(2.0)  # forgetting counts too
    assert A.alp_of_history([5]) == 0.0
    assert A.alp_of_history([]) == 0.0


def test_cluster_histories_hand_computed():
    perf = np.array([1.0, 3.0, 10.0, 5.0, 7.0, 0.0])
    clusters = np.array([0, 0, 1, 0, 1, 0])
    epochs = np.array([0, 0, 0, 1, 2, 3])
    values, lengths = A.cluster_histories(perf, clusters, epochs, n_clusters=3, window=3)
    # cluster 0: epoch means 2 (e0), 5 (e1), 0 (e3) -> window 3 keeps all; cluster 1: 10 (e0), 7 (e2)
    np.testing.assert_array_equal(lengths, [3, 2, 0])
    np.testing.assert_allclose(values[0], [2.0, 5.0, 0.0])
    np.testing.assert_allclose(values[1, :2], [10.0, 7.0])
    values, lengths = A.cluster_histories(perf, clusters, epochs, n_clusters=3, window=2)
    np.testing.assert_allclose(values[0], [5.0, 0.0])  # only the last 2 epochs of cluster 0
    np.testing.assert_array_equal(lengths, [2, 2, 0])
    np.testing.assert_allclose(A.alp_from_histories(values, lengths), [5.0, 3.0, 0.0])


def naive_histories(perf, clusters, epochs, K, window):
    hs = []
    for c in range(K):
        h = [perf[(clusters == c) & (epochs == e)].mean() for e in np.unique(epochs[clusters == c])]
        hs.append(h[-window:])
    return hs


def test_batched_alp_matches_naive_loop():
    rng = np.random.default_rng(0)
    P, K = 3000, 7
    perf = rng.normal(size=P)
    clusters = rng.integers(K, size=P)
    epochs = np.sort(rng.integers(200, size=P))
    values, lengths = A.cluster_histories(perf, clusters, epochs, K, 50)
    got = A.alp_from_histories(values, lengths)
    for c, h in enumerate(naive_histories(perf, clusters, epochs, K, 50)):
        assert lengths[c] == len(h)
        np.testing.assert_allclose(values[c, : len(h)], h)
        assert got[c] == pytest.approx(A.alp_of_history(h))
    # odd lengths too
    values, lengths = A.cluster_histories(perf, clusters, epochs, K, 7)
    for c, h in enumerate(naive_histories(perf, clusters, epochs, K, 7)):
        assert A.alp_from_histories(values, lengths)[c] == pytest.approx(A.alp_of_history(h))


def test_bandit_probabilities_hand_computed():
    # T = 1: 0.8 * [1/3, 2/3, 0] + 0.2 / 3
    p = B.cluster_probabilities(np.array([0.1, 0.2, 0.0]), np.ones(3, bool), temperature=1.0)
    np.testing.assert_allclose(p, [0.8 / 3 + 0.2 / 3, 1.6 / 3 + 0.2 / 3, 0.2 / 3])
    # T = 5: ALP^5 = [1, 32] -> 0.8 * [1/33, 32/33] + 0.1
    p = B.cluster_probabilities(np.array([1.0, 2.0]), np.ones(2, bool), temperature=5.0)
    np.testing.assert_allclose(p, [0.8 / 33 + 0.1, 0.8 * 32 / 33 + 0.1])
    # tiny ALPs do not underflow: the same ratios
    np.testing.assert_allclose(B.cluster_probabilities(np.array([1e-80, 2e-80]), np.ones(2, bool)), p)
    # clusters without stored states are never chosen, C counts the others
    p3 = B.cluster_probabilities(np.array([1.0, 2.0, 9.0]), np.array([True, True, False]))
    np.testing.assert_allclose(p3, [*p, 0.0])
    # all ALPs zero -> uniform; GRIM-UNI -> uniform
    np.testing.assert_allclose(B.cluster_probabilities(np.zeros(4), np.ones(4, bool)), np.full(4, 0.25))
    np.testing.assert_allclose(
        B.cluster_probabilities(np.array([1.0, 5.0]), np.ones(2, bool), mode=ClusterSampling.uni), [0.5, 0.5]
    )
    with pytest.raises(TypeError, match="ClusterSampling"):
        B.cluster_probabilities(np.ones(2), np.ones(2, bool), mode="ucb")


def test_masked_distribution_and_prior_hand_computed():
    labels = np.array([0, 0, 1, 1])
    prior = B.cluster_prior(labels, 0)
    np.testing.assert_allclose(prior, [0.5, 0.5, 0, 0])
    np.testing.assert_allclose(B.masked_distribution(prior, np.array([0.1, 0.3, 0.2, 0.4])), [0.25, 0.75, 0, 0])
    with pytest.raises(ValueError, match="holds no stored state"):
        B.cluster_prior(labels, 2)


def test_batched_sampler_matches_naive_per_goal_loop():
    rng = np.random.default_rng(0)
    N, K, n = 40, 4, 200_000
    labels = rng.integers(K, size=N)
    p_imgep = rng.random(N) ** 3
    p_imgep[labels == 3] = 0.0  # a cluster the underlying sampler gives no mass: uniform fallback
    p_imgep /= p_imgep.sum()
    pc = np.array([0.1, 0.2, 0.3, 0.4])
    goal_clusters = rng.choice(K, size=n, p=pc)
    batched = B.sample_in_clusters(p_imgep, labels, goal_clusters, np.random.default_rng(1))
    assert np.all(labels[batched] == goal_clusters)
    # naive: per goal, the masked distribution of its cluster
    rng2 = np.random.default_rng(2)
    naive = np.empty(20_000, np.int64)
    for j, c in enumerate(goal_clusters[:20_000]):
        prior = B.cluster_prior(labels, c)
        p = B.masked_distribution(prior, p_imgep) if p_imgep[labels == c].sum() > 0 else prior
        naive[j] = rng2.choice(N, p=p)
    expected = np.zeros(N)
    for c in range(K):
        m = labels == c
        q = p_imgep * m
        q = q / q.sum() if q.sum() > 0 else m / m.sum()
        expected += pc[c] * q
    f_b = np.bincount(batched, minlength=N) / n
    f_n = np.bincount(naive, minlength=N) / len(naive)
    np.testing.assert_allclose(f_b, expected, atol=0.004)
    np.testing.assert_allclose(f_n, expected, atol=0.01)


def test_synthetic_rising_cluster_wins_noisy_cluster_at_floor():
    res = simulate(epochs=100, seed=0)
    late = res["sampled"][50:].sum(0) / res["sampled"][50:].sum()
    assert late[0] > 0.75  # the learnable cluster gets most of the goals
    floor = 0.2 / 3
    assert late[2] < 2 * floor  # the distractor stays near the 0.2/C floor
    assert np.all(res["probs"][50:, 2] < floor + 0.05)
    # GRIM-UNI ignores ALP
    uni = simulate(epochs=60, seed=0, mode=ClusterSampling.uni)
    np.testing.assert_allclose(uni["probs"], 1 / 3)


def naive_noise(h):
    """Loop version of alp_noise_from_histories for one history (list)."""
    n = len(h)
    m = n // 2
    if m == 0:
        return 0.0
    first, second = np.array(h[:m]), np.array(h[n - m :])
    if m == 1:
        s2 = (second[0] - first[0]) ** 2 / 2
    else:
        s2 = (((first - first.mean()) ** 2).sum() + ((second - second.mean()) ** 2).sum()) / (2 * m - 2)
    return 2 * np.sqrt(s2) / np.sqrt(np.pi * m)


def test_alp_noise_hand_computed():
    values = np.array(
        [
            [1.0, 3.0, 2.0, 6.0, 0.0],  # halves (1, 3), (2, 6): within-half ss 2 + 8, dof 2 -> s^2 5
            [1.0, 2.0, 100.0, 3.0, 4.0],  # odd: the middle 100 is in neither half; s^2 = 1 / 2
            [1.0, 4.0, 0.0, 0.0, 0.0],  # two entries: s^2 = (4 - 1)^2 / 2
            [7.0, 0.0, 0.0, 0.0, 0.0],  # one entry: 0
        ]
    )
    lengths = np.array([4, 5, 2, 1])
    noise = A.alp_noise_from_histories(values, lengths)
    expected = [
        2 * np.sqrt(5) / np.sqrt(2 * np.pi),  # 1.78412
        2 * np.sqrt(0.5) / np.sqrt(2 * np.pi),  # 0.56419
        np.sqrt(2 / np.pi) * 3.0,  # 2.39365 = sqrt(2 / pi) * ALP
        0.0,
    ]
    np.testing.assert_allclose(noise, expected, rtol=1e-12)
    assert noise[0] == pytest.approx(1.78412, abs=1e-5)


def test_alp_noise_batched_equals_loop():
    rng = np.random.default_rng(3)
    W = 9
    lengths = rng.integers(0, W + 1, 40)
    values = rng.normal(size=(40, W))
    got = A.alp_noise_from_histories(values, lengths)
    want = [naive_noise(list(values[c, : lengths[c]])) for c in range(40)]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_alp_noise_is_the_mean_alp_of_iid_histories():
    """Histories of i.i.d. N(0, 1) entries (n = 50): the paper's ALP averages 2 / sqrt(25 pi) = 0.2257,
    and so does the noise estimate; a history with a real step keeps an ALP well above its noise."""
    rng = np.random.default_rng(0)
    values = rng.normal(size=(4000, 50))
    lengths = np.full(4000, 50)
    expected = 2 / np.sqrt(25 * np.pi)
    assert A.alp_from_histories(values, lengths).mean() == pytest.approx(expected, rel=0.03)
    assert A.alp_noise_from_histories(values, lengths).mean() == pytest.approx(expected, rel=0.03)
    step = values[:100] * 0.1 + np.repeat([0.0, 1.0], 25)[None, :]  # progress of 1, noise 0.1
    alp, noise = A.alp_from_histories(step, lengths[:100]), A.alp_noise_from_histories(step, lengths[:100])
    assert np.all(alp > 0.9) and np.all(noise < 0.05)  # the step does not inflate the within-half spread
    assert np.all(A.denoised_alp(alp, noise) > 0.85)


def test_alp_shuffled_hand_computed():
    rng = np.random.default_rng(0)
    # {0, 0, 1, 1} shuffled: the first half is {0, 0} or {1, 1} (ALP 1) with probability 1/3, else ALP 0
    got = A.alp_shuffled(np.array([[0.0, 0.0, 1.0, 1.0], [5.0, 7.0, 99.0, 99.0], [3.0] * 4]), [4, 2, 4], rng, 20000)
    assert got[0] == pytest.approx(1 / 3, abs=0.01)
    assert got[1] == 2.0  # two entries: |5 - 7| whatever the order; the padding never enters
    assert got[2] == 0.0
    with pytest.raises(ValueError, match="n_perm"):
        A.alp_shuffled(np.zeros((1, 2)), [2], rng, 0)


def test_denoised_alp_hand_computed():
    np.testing.assert_allclose(A.denoised_alp([0.5, 0.1, 0.3], [0.2, 0.2, 0.3]), [0.3, 0.0, 0.0])
    with pytest.raises(ValueError, match="same shape"):
        A.denoised_alp([0.5, 0.1], [0.2])
