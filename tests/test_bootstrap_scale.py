"""The moving-block bootstrap's streaming implementation (issue 23) against two oracles: the
earlier dense implementation (cumulative sums of the whole (frames, draws × columns) array and a
sparse product; kept here verbatim as the reference, bit for bit) and a brute-force replicate
built block by block from the definition in :mod:`analysis.evaluation.stats`."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from analysis.core.errors import ParameterError
from analysis.evaluation import stats
from analysis.evaluation.stats import moving_block_bootstrap


def dense_reference(series, *, block=150, n_boot=1000, rng=None, resample_draws=True):
    """The implementation before issue 23 (full (D, T, k) arrays only)."""
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(
        0 if rng is None else rng)
    arrs = [np.asarray(s, dtype=np.float64) for s in series]
    D, k = arrs[0].shape[0], arrs[0].shape[2]
    total = sum(a.sum(axis=(0, 1)) for a in arrs)
    point = total / (D * sum(a.shape[1] for a in arrs))
    w = (rng.multinomial(D, np.full(D, 1.0 / D), size=n_boot).astype(np.float64)
         if resample_draws and D > 1 else np.ones((n_boot, D)))
    sums = np.zeros((n_boot, k))
    frames = 0
    for a in arrs:
        T = a.shape[1]
        L = min(block, T)
        nb = max(1, int(round(T / L)))
        frames += nb * L
        A = np.empty((T + L, D * k))
        A[0] = 0.0
        A[1:T + 1] = a.transpose(1, 0, 2).reshape(T, D * k)
        A[T + 1:] = A[1:L]
        np.cumsum(A, axis=0, out=A)
        BS = A[L:] - A[:T]
        starts = rng.integers(0, T, size=(n_boot, nb))
        counts = sparse.csr_matrix((np.ones(n_boot * nb), (np.repeat(np.arange(n_boot), nb),
                                                           starts.ravel())), shape=(n_boot, T))
        R = counts @ BS
        sums += np.einsum("bd,bdk->bk", w, np.asarray(R).reshape(n_boot, D, k))
    return point, sums / (D * frames)


def brute_force(series, *, block, n_boot, rng):
    """Each replicate from the definition: draw weights, then every recording rebuilt from
    round(T / L) circular blocks of L frames; the column mean pooled over draws and frames."""
    arrs = [np.asarray(s, dtype=np.float64) for s in series]
    D, k = arrs[0].shape[0], arrs[0].shape[2]
    w = rng.multinomial(D, np.full(D, 1.0 / D), size=n_boot) if D > 1 else np.ones((n_boot, 1))
    starts = []
    for a in arrs:
        T = a.shape[1]
        L = min(block, T)
        starts.append((L, rng.integers(0, T, size=(n_boot, max(1, int(round(T / L)))))))
    reps = np.zeros((n_boot, k))
    for b in range(n_boot):
        num, den = np.zeros(k), 0.0
        for a, (L, st) in zip(arrs, starts):
            T = a.shape[1]
            idx = np.concatenate([(s + np.arange(L)) % T for s in st[b]])
            num += np.einsum("d,dtk->k", w[b].astype(float), a[:, idx, :])
            den += D * idx.size
        reps[b] = num / den
    return reps


SHAPES = [[(3, 400, 2), (3, 200, 2)],      # two recordings
          [(10, 3000, 37)],                 # many columns: several chunks
          [(1, 300, 1)],                    # one draw, one column
          [(4, 1000, 1)],
          [(5, 20, 7), (5, 3000, 7)],       # a recording shorter than a block
          [(2, 150, 3)]]                    # exactly one block


@pytest.mark.parametrize("shapes", SHAPES)
@pytest.mark.parametrize("chunk", [1 << 18, 64])
def test_streaming_bootstrap_is_bit_identical_to_the_dense_one(shapes, chunk, rng, monkeypatch):
    monkeypatch.setattr(stats, "CHUNK_FLOATS", chunk)
    arrs = [rng.standard_normal(sh) * 3 + 1 for sh in shapes]
    for resample in (True, False):
        p0, r0 = dense_reference(arrs, block=150, n_boot=200, rng=7, resample_draws=resample)
        p1, r1 = moving_block_bootstrap(arrs, block=150, n_boot=200, rng=7,
                                        resample_draws=resample)
        np.testing.assert_array_equal(p1, p0)
        np.testing.assert_array_equal(r1, r0)


@pytest.mark.parametrize("chunk", [1 << 18, 64])
def test_parts_with_shared_columns_equal_the_concatenated_series(chunk, rng, monkeypatch):
    """A recording given as parts (one with a single draw, broadcast) gives exactly what the
    concatenated (D, T, k) array gives: as ``table1.differences`` passes its fixed columns."""
    monkeypatch.setattr(stats, "CHUNK_FLOATS", chunk)
    recs, parts = [], []
    for T in (900, 400):
        a, b = rng.standard_normal((6, T, 15)), rng.standard_normal((6, T, 15))
        f = rng.standard_normal((1, T, 9))
        recs.append(np.concatenate([a, b, np.broadcast_to(f, (6, T, 9))], axis=2))
        parts.append([a, b, f])
    p0, r0 = dense_reference(recs, block=90, n_boot=300, rng=3)
    p1, r1 = moving_block_bootstrap(parts, block=90, n_boot=300, rng=3)
    np.testing.assert_array_equal(p1, p0)
    np.testing.assert_array_equal(r1, r0)


def test_replicates_match_the_brute_force_definition(rng):
    arrs = [rng.standard_normal((3, 47, 4)), rng.standard_normal((3, 8, 4))]
    _, reps = moving_block_bootstrap(arrs, block=10, n_boot=100, rng=np.random.default_rng(11))
    np.testing.assert_allclose(reps, brute_force(arrs, block=10, n_boot=100,
                                                 rng=np.random.default_rng(11)), rtol=1e-12)


def test_parts_are_checked(rng):
    a = rng.standard_normal((3, 100, 2))
    with pytest.raises(ParameterError, match=r"series\[0\].*expected \(3, n_frames, 4\)"):
        moving_block_bootstrap([[a, rng.standard_normal((2, 100, 2))],
                                [a, a]], n_boot=100)  # a part with 2 of 3 draws
    with pytest.raises(ParameterError, match=r"series\[1\]"):
        moving_block_bootstrap([[a, a], [a, rng.standard_normal((3, 99, 2))]], n_boot=100)
    with pytest.raises(ParameterError, match="NaN"):
        moving_block_bootstrap([[a, np.full((1, 100, 1), np.nan)]], n_boot=100)
    with pytest.raises(ParameterError, match="expected"):
        moving_block_bootstrap([[a[0]]], n_boot=100)
