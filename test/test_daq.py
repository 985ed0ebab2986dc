"""The DAQ decimator against a plain numpy FIR, fed in pieces and through a change of basis."""
from __future__ import annotations

import numpy as np

from rotor_twin.core.daq import Decimator


def _reference(history: np.ndarray, rows: np.ndarray, h: np.ndarray, stage2: int, D: int) -> np.ndarray:
    """Output k = sum_i h[i] x[stage2 k - D + i], x = the primed history followed by ``rows``."""
    x = np.concatenate([history, rows])          # x[0] is stage-1 index -D
    n_out = (rows.shape[0] - 1 - D) // stage2 + 1
    return np.array([h @ x[stage2 * k:stage2 * k + h.shape[0]] for k in range(n_out)])


def test_outputs_equal_the_direct_fir_whatever_the_pieces():
    rng = np.random.default_rng(3)
    nch, stage2 = 5, 9
    rows = rng.standard_normal((700, nch))
    y0 = rng.standard_normal(nch)
    dec = Decimator(nch, 9, stage2)
    dec.prime(y0)
    got, start = [], 0
    for n in (1, 8, 100, 250, 3, 338):            # through free_rows/commit and through push
        if n % 2:
            dec.push(rows[start:start + n])
        else:
            dec.free_rows(n)[:] = rows[start:start + n]
            dec.commit(n)
        start += n
        k = dec._ready_count
        if k:
            got.append(dec.pop(k)[1])
    ref = _reference(np.repeat(y0[None, :], dec.D, axis=0), rows, dec.h, stage2, dec.D)
    got = np.concatenate(got)
    assert got.shape == ref.shape
    # the kernel sums 8 taps at a time (reassociated): equal to roundoff
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14 * np.abs(rows).max())


def test_transform_of_the_history_commutes_with_the_filter():
    rng = np.random.default_rng(4)
    nch = 4
    A = rng.standard_normal((nch, 3))                # rows in basis 1 -> rows in basis 2 (3 channels)
    rows = rng.standard_normal((400, nch))
    a, b = Decimator(nch, 9, 9), Decimator(3, 9, 9)
    a.prime(np.zeros(nch))
    b.prime(np.zeros(3))
    a.push(rows[:200])
    a.transform(lambda r: r @ A, 3)
    a.push(rows[200:] @ A)
    b.push(rows @ A)
    np.testing.assert_allclose(a.pop(a._ready_count)[1], b.pop(b._ready_count)[1], rtol=0, atol=1e-13)
