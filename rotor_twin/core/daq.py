"""Decimation of the solver's output to the DAQ rate, with an anti-aliasing filter (DESIGN 3.7).

Two stages, as a sigma-delta front end does: a boxcar mean over ``stage1`` solver steps centred on
each stage-1 instant (done in the kernel, one add per channel and step), then a linear-phase FIR
low-pass evaluated only at the output instants (polyphase). The FIR passes 0-0.39 fs flat (the
alias-free band of a typical DAQ, 800 Hz at 2048 Hz) and stops from 0.61 fs, so that whatever
aliases lands above 0.39 fs. Its delay is a whole number of output samples and is compensated:
sample k is stamped with the time it represents, k / fs.
"""
from __future__ import annotations

import numpy as np
import scipy.signal

from .kernels import fir_decimate

__all__ = ["Decimator", "antialias_fir"]


def antialias_fir(stage2: int, half_length_out: int = 9) -> np.ndarray:
    """FIR taps (odd length ``2 D + 1``, D = half_length_out * stage2) at the stage-1 rate.

    Band edges relative to the output rate fs: pass to 0.39 fs, stop from 0.61 fs (Kaiser window,
    about 60 dB); unit gain at DC.
    """
    D = half_length_out * stage2
    fs1 = float(stage2)   # output rate = 1
    h = scipy.signal.firwin(2 * D + 1, 0.5, window=("kaiser", 5.65), fs=fs1)
    return h / h.sum()


class Decimator:
    """Stage-2 decimator with state: stage-1 samples in, output samples out, none lost.

    Parameters
    ----------
    n_channels : int
    stage1 : int
        Solver steps per stage-1 sample (informational, sets :meth:`step_needed`).
    stage2 : int
        Stage-1 samples per output sample.
    """

    def __init__(self, n_channels: int, stage1: int, stage2: int):
        self.n_channels, self.stage1, self.stage2 = n_channels, stage1, stage2
        self.h = antialias_fir(stage2)
        self.D = (self.h.shape[0] - 1) // 2
        self.next_index = 0
        # stage-1 samples kept (the history the filter still needs, then the new ones) are the
        # first _n rows of _store; new rows are written in place after them (see free_rows)
        self._store = np.zeros((0, n_channels))
        self._n = 0
        self._buf_start = 0       # stage-1 index of _store[0]
        self._ready: list[np.ndarray] = []
        self._ready_count = 0

    @property
    def _buf(self) -> np.ndarray:
        return self._store[:self._n]

    def prime(self, y0: np.ndarray, first_index: int = 0) -> None:
        """Start at output index ``first_index`` with history equal to ``y0`` (a steady past).

        The stage-1 sample at index stage2 * first_index is the next one pushed.
        """
        self.next_index = first_index
        m0 = self.stage2 * first_index
        self._store = np.repeat(y0[None, :], self.D, axis=0)
        self._n = self.D
        self._buf_start = m0 - self.D
        self._ready, self._ready_count = [], 0

    def transform(self, fn, n_channels: int) -> None:
        """Apply the linear map ``fn`` (rows -> rows) to the history and the formed samples."""
        self._store = np.ascontiguousarray(fn(self._buf))
        self._n = self._store.shape[0]
        self._ready = [fn(r) for r in self._ready]
        self.n_channels = n_channels

    def step_needed(self, index: int) -> int:
        """Stage-1 index that must be complete before output ``index`` can be formed."""
        return self.stage2 * index + self.D

    def free_rows(self, n: int) -> np.ndarray:
        """Room for ``n`` new stage-1 samples, (n, n_channels) C-contiguous, to fill and :meth:`commit`.

        The solver's kernels write their samples here directly (no copy between kernel and filter).
        """
        if self._store.shape[0] < self._n + n:
            new = np.empty((2 * (self._n + n), self.n_channels))    # room for the next ones too
            new[:self._n] = self._store[:self._n]
            self._store = new
        return self._store[self._n:self._n + n]

    def commit(self, n: int) -> None:
        """Take the first ``n`` rows written into :meth:`free_rows` and form every output now complete."""
        self._n += n
        end = self._buf_start + self._n          # one past the last stage-1 index
        k_last = (end - 1 - self.D) // self.stage2
        k0 = self.next_index
        if k_last < k0:
            return
        nk = k_last - k0 + 1
        y = np.empty((nk, self.n_channels))
        base = self.stage2 * k0 - self.D - self._buf_start
        fir_decimate(self._store, self.h, base, self.stage2, nk, y)
        self._ready.append(y)
        self._ready_count += nk
        self.next_index = k_last + 1
        # keep the history the next outputs need, moved to the front of the store
        keep_from = self.stage2 * self.next_index - self.D - self._buf_start
        kept = self._n - keep_from
        self._store[:kept] = self._store[keep_from:self._n]
        self._n = kept
        self._buf_start += keep_from

    def push(self, rows: np.ndarray) -> None:
        """Append stage-1 samples (m, n_channels) and form every output sample now complete."""
        self.free_rows(rows.shape[0])[:] = rows
        self.commit(rows.shape[0])

    def pop(self, n: int) -> tuple[int, np.ndarray]:
        """Take the oldest ``n`` formed samples: (index of the first, array (n, n_channels))."""
        if n > self._ready_count:
            raise RuntimeError(f"internal: {n} samples asked, {self._ready_count} formed")
        y = np.concatenate(self._ready) if len(self._ready) > 1 else self._ready[0]
        first = self.next_index - self._ready_count
        out, rest = y[:n], y[n:]
        self._ready = [rest] if rest.shape[0] else []
        self._ready_count -= n
        return first, out
