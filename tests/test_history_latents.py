"""GRIMGEP's history latents (``grimgep.grim.wrapper.ChunkedLatents``): the same bits as encoding the
whole history each epoch, with only the new pairs' chunk encoded while the reward VAE is unchanged."""

import numpy as np
import torch

from grimgep.grim import wrapper
from grimgep.grim.wrapper import ChunkedLatents
from grimgep.imgep.config import VAEConfig
from grimgep.imgep.vae import LATENT_CHUNK, ConvVAE


def test_equals_encoding_the_whole_history_bit_for_bit_with_the_reward_vae():
    torch.manual_seed(0)
    vae = ConvVAE(VAEConfig()).eval()
    encode = lambda x: vae.latent_means(x, torch.device("cpu"))  # noqa: E731
    images = np.random.default_rng(0).integers(0, 255, (LATENT_CHUNK + 300, 48, 48, 3), dtype=np.uint8)
    cache = ChunkedLatents()
    for n in (10, 500, LATENT_CHUNK, LATENT_CHUNK + 7, LATENT_CHUNK + 300):  # a history growing epoch by epoch
        np.testing.assert_array_equal(cache(encode, images, n), encode(images[:n]))
    assert len(cache.chunks) == 1
    with torch.no_grad():  # the VAE trains: every latent changes, and so does the result
        vae.fc_mu.bias.add_(0.01)
    np.testing.assert_array_equal(cache(encode, images, LATENT_CHUNK + 300), encode(images[: LATENT_CHUNK + 300]))


def test_only_the_new_chunk_is_encoded_until_the_vae_changes(monkeypatch):
    monkeypatch.setattr(wrapper, "LATENT_CHUNK", 4)
    calls = []
    shift = [0.0]

    def encode(x):  # chunks of 4 like the real one; records what it is asked to encode
        calls.append(len(x))
        return x.reshape(len(x), -1)[:, :2].astype(np.float32) + shift[0]

    images = np.arange(11 * 3, dtype=np.uint8).reshape(11, 1, 1, 3)
    cache = ChunkedLatents()
    np.testing.assert_array_equal(cache(encode, images, 6), encode(images[:6]))
    assert calls[:3] == [1, 4, 2]  # probe, first chunk, tail
    calls.clear()
    np.testing.assert_array_equal(cache(encode, images, 11), encode(images[:11]))
    assert calls[:3] == [1, 4, 3]  # probe, the second chunk (new), tail: the first chunk is not encoded again
    calls.clear()
    shift[0] = 1.0  # another VAE: the probe differs and every chunk is encoded again
    np.testing.assert_array_equal(cache(encode, images, 11), encode(images[:11]))
    assert calls[:4] == [1, 4, 4, 3]
