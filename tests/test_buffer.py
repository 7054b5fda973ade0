import numpy as np
import pytest

from grimgep.imgep.buffer import EpisodeBuffer, HERConfig, latent_reward

T, L = 5, 4


def filled_buffer(n_episodes=6, capacity=60):
    rng = np.random.default_rng(0)
    buf = EpisodeBuffer(capacity, T, (6, 6, 3), 3, L)
    for _ in range(n_episodes):
        buf.add_episodes(
            rng.integers(0, 255, (1, T + 1, 6, 6, 3), dtype=np.uint8),
            rng.uniform(-1, 1, (1, T, 3)).astype(np.float32),
            rng.integers(0, 255, (1, 6, 6, 3), dtype=np.uint8),
            rng.normal(size=(1, T + 1, L)).astype(np.float32),
            rng.normal(size=(1, L)).astype(np.float32),
        )
    return buf


def test_ring_and_flat_indices():
    buf = EpisodeBuffer(20, T, (6, 6, 3), 3, L)  # 20 // 6 = 3 episode slots
    assert buf.max_episodes == 3 and buf.capacity == 18
    ep = lambda v: (
        np.full((1, T + 1, 6, 6, 3), v, np.uint8),
        np.zeros((1, T, 3), np.float32),  # noqa: E731
        np.zeros((1, 6, 6, 3), np.uint8),
        np.full((1, T + 1, L), v, np.float32),
        np.zeros((1, L), np.float32),
    )
    for v in range(3):
        flat = buf.add_episodes(*ep(v))
    np.testing.assert_array_equal(flat, np.arange(12, 18))  # slot 2 -> states 12..17
    flat = buf.add_episodes(*ep(7))  # the 4th episode replaces slot 0
    np.testing.assert_array_equal(flat, np.arange(0, 6))
    assert buf.n_states == 18
    assert (buf.flat_obs()[:6] == 7).all() and (buf.flat_obs()[6:12] == 1).all()
    np.testing.assert_array_equal(buf.flat_latents()[flat], np.full((6, L), 7))


def test_her_fractions_future_goals_and_rewards():
    buf = filled_buffer()
    rng = np.random.default_rng(1)
    picks = []

    def goal_states(n, r):
        g = r.integers(buf.n_states, size=n)
        picks.append(g)
        return g

    b = buf.sample_her(20_000, rng, HERConfig(), goal_states)
    frac = np.bincount(b.kind, minlength=3) / len(b.kind)
    np.testing.assert_allclose(frac, [0.2, 0.5, 0.3], atol=0.015)
    fut = b.kind == 2
    assert np.all(b.goal_flat[fut] // (T + 1) == b.episode[fut])  # same episode
    assert np.all(b.goal_flat[fut] % (T + 1) > b.step[fut])  # a later step
    assert np.all(b.goal_flat[fut] % (T + 1) <= T)
    # every later step is used (t' uniform in [t+1, T])
    t0 = fut & (b.step == 0)
    assert set(np.unique(b.goal_flat[t0] % (T + 1))) == set(range(1, T + 1))
    np.testing.assert_array_equal(b.goal_flat[b.kind == 1], np.concatenate(picks))
    # goals, observations and rewards from the cached latents, by a naive loop
    for i in range(0, 20_000, 997):
        e, t = b.episode[i], b.step[i]
        z, zn = buf.latents[e, t], buf.latents[e, t + 1]
        zg = buf.goal_latents[e] if b.kind[i] == 0 else buf.flat_latents()[b.goal_flat[i]]
        np.testing.assert_allclose(b.obs[i], np.concatenate([z, zg]))
        np.testing.assert_allclose(b.next_obs[i], np.concatenate([zn, zg]))
        np.testing.assert_allclose(b.rewards[i], -np.sqrt(((zn - zg) ** 2).sum()), rtol=1e-6)
        np.testing.assert_array_equal(b.actions[i], buf.actions[e, t])


def test_latent_reward_hand_computed():
    np.testing.assert_allclose(latent_reward(np.array([[3.0, 4.0], [1.0, 1.0]]), np.zeros((2, 2))), [-5.0, -np.sqrt(2)])


def test_refresh_latents_uses_encoder():
    buf = filled_buffer()
    buf.refresh_latents(lambda imgs: imgs.reshape(len(imgs), -1)[:, :L].astype(np.float32))
    np.testing.assert_array_equal(buf.flat_latents(), buf.flat_obs().reshape(buf.n_states, -1)[:, :L])
    np.testing.assert_array_equal(buf.goal_latents[:6], buf.goal_images[:6].reshape(6, -1)[:, :L])


def test_state_dict_roundtrip():
    """Every stored array and counter survives, through a wrapped ring (12 episodes in 10 slots):
    the restored buffer samples the same HER batches and gets the next episode in the same slot."""
    buf = filled_buffer(n_episodes=12)
    other = EpisodeBuffer(60, T, (6, 6, 3), 3, L)
    other.load_state_dict(buf.state_dict())
    for k in EpisodeBuffer.ARRAYS:
        np.testing.assert_array_equal(getattr(other, k), getattr(buf, k), err_msg=k)
    assert (
        (other.ptr, other.n_episodes, other.episodes_added, other.n_states)
        == (buf.ptr, buf.n_episodes, buf.episodes_added, buf.n_states)
        == (2, 10, 12, 60)
    )
    goals = lambda n, r: r.integers(1, buf.n_states, size=n)  # noqa: E731
    a = buf.sample_her(64, np.random.default_rng(1), HERConfig(), goals)
    b = other.sample_her(64, np.random.default_rng(1), HERConfig(), goals)
    for f in ("obs", "actions", "rewards", "next_obs", "kind", "episode", "step", "goal_flat"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    ep = filled_buffer(n_episodes=1)
    args = (ep.obs[:1], ep.actions[:1], ep.goal_images[:1], ep.latents[:1], ep.goal_latents[:1])
    np.testing.assert_array_equal(buf.add_episodes(*args), other.add_episodes(*args))


def test_errors():
    with pytest.raises(ValueError, match="holds no episode"):
        EpisodeBuffer(3, T, (6, 6, 3), 3, L)
    with pytest.raises(ValueError, match="sum to 1"):
        HERConfig(0.5, 0.5, 0.5).validate()
    with pytest.raises(RuntimeError, match="empty"):
        EpisodeBuffer(60, T, (6, 6, 3), 3, L).sample_her(4, np.random.default_rng(0), HERConfig(), None)


def test_the_buffer_holds_no_ground_truth():
    """Pixels, actions and what is computed from them: no categories, no ground-truth vectors."""
    buf = filled_buffer(n_episodes=1)
    assert not any(hasattr(buf, k) for k in ("categories", "gt", "flat_categories", "flat_gt"))
    assert set(buf.state_dict()) >= set(EpisodeBuffer.ARRAYS) and "categories" not in buf.state_dict()


def short_episode_buffer():
    """Slot 0: a full episode; slot 1: one that terminated after 2 steps; slot 2: truncated after 3."""
    rng = np.random.default_rng(3)
    buf = EpisodeBuffer(18, T, (6, 6, 3), 3, L)
    obs = rng.integers(0, 255, (3, T + 1, 6, 6, 3), dtype=np.uint8)
    lat = rng.normal(size=(3, T + 1, L)).astype(np.float32)
    buf.add_episodes(
        obs,
        rng.uniform(-1, 1, (3, T, 3)).astype(np.float32),
        obs[:, -1],
        lat,
        lat[:, -1],
        lengths=np.array([T, 2, 3]),
        terminated=np.array([False, True, False]),
    )
    return buf


def test_episodes_that_end_early_are_stored_as_they_are():
    """Flat states past an episode's end are padding: neither valid nor goal candidates
    (slot 1 of length 2 holds states 6..11: 6 is its reset frame, 7, 8 its states, 9..11 padding)."""
    buf = short_episode_buffer()
    want_valid = np.array([1] * 6 + [1, 1, 1, 0, 0, 0] + [1, 1, 1, 1, 0, 0], bool)
    np.testing.assert_array_equal(buf.valid, want_valid)
    np.testing.assert_array_equal(buf.goal_candidates, want_valid & (np.arange(18) % (T + 1) != 0))
    np.testing.assert_array_equal(buf.lengths, [T, 2, 3])
    # a later full episode in the same slot makes its states valid again
    buf.add_episodes(*(x[:1] for x in (buf.obs, buf.actions, buf.goal_images, buf.latents, buf.goal_latents)))
    buf.add_episodes(*(x[:1] for x in (buf.obs, buf.actions, buf.goal_images, buf.latents, buf.goal_latents)))
    assert buf.valid[6:12].all() and buf.lengths[1] == T and not buf.terminated[1]


def test_her_never_relabels_across_an_episode_end():
    """Transitions lie inside their episode, future goals in the same episode no later than its
    last state, and only the last transition of a terminated episode is done."""
    buf = short_episode_buffer()
    b = buf.sample_her(20_000, np.random.default_rng(0), HERConfig(0.0, 0.0, 1.0), None)
    length = buf.lengths[b.episode]
    assert np.all(b.step < length)
    assert np.all(b.goal_flat // (T + 1) == b.episode)
    tf = b.goal_flat % (T + 1)
    assert np.all((tf > b.step) & (tf <= length))
    want_done = (b.episode == 1) & (b.step == 1)  # slot 1 terminated after 2 transitions
    np.testing.assert_array_equal(b.dones, want_done.astype(np.float32))
    assert set(np.unique(b.step[b.episode == 2])) == {0, 1, 2}  # truncated: every step, none done
    # a buffer in which no episode terminated gives no dones (the SAC target's sum is skipped)
    assert (
        filled_buffer().sample_her(8, np.random.default_rng(0), HERConfig(), lambda n, r: np.ones(n, int)).dones is None
    )
