"""The counter-based sensor-noise stream (``ppr_rs.noise``; the Rust core's ``noise.rs`` pins the
same numbers bitwise in its unit tests)."""

from __future__ import annotations

import numpy as np
import pytest

from ppr_rs import noise


def test_words_are_numpy_philox_blocks_one_and_two() -> None:
    # Block b of (seed, sample, period) is Philox4x64-10 at counter (b, period, stream, 0):
    # NumPy increments the counter before it generates, so start one below.
    key = np.array([5, 9], dtype=np.uint64)
    for period in (0, 1, 12345):
        gen = np.random.Philox(
            key=key, counter=np.array([1, period, noise.SENSOR_STREAM, 0], dtype=np.uint64)
        )
        second_block = gen.random_raw(4)
        assert np.array_equal(noise.raw_words(5, 9, period)[4:], second_block)


def test_stream_is_a_pure_function_of_its_key() -> None:
    a = noise.normals(3, 7, 100)
    assert np.array_equal(a, noise.normals(3, 7, 100))
    for other in ((4, 7, 100), (3, 8, 100), (3, 7, 101)):
        assert not np.array_equal(a, noise.normals(*other))


def test_normals_moments_within_sampling_error() -> None:
    z = np.concatenate([noise.normals(11, s, k) for s in range(20) for k in range(250)])
    m = z.size  # 40,000 normals
    assert abs(z.mean()) < 5 / np.sqrt(m)
    assert abs(z.var() - 1.0) < 5 * np.sqrt(2 / m)
    # Channels are independent: the lag-one correlation within a measurement is ~0.
    pairs = z.reshape(-1, noise.CHANNELS)
    r = np.corrcoef(pairs[:, 0], pairs[:, 1])[0, 1]
    assert abs(r) < 5 / np.sqrt(pairs.shape[0])


@pytest.mark.parametrize("bad", [("seed", -1), ("sample", 2**64), ("period", -5)])
def test_out_of_range_keys_are_refused(bad: tuple[str, int]) -> None:
    kw = {"seed": 0, "sample": 0, "period": 0, bad[0]: bad[1]}
    with pytest.raises(ValueError, match=bad[0]):
        noise.normals(**kw)
