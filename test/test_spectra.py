"""Amplitude spectra: coherent-gain scaling, the streaming running spectrum, parameter checks."""
from __future__ import annotations

import re

import numpy as np
import pytest

from rotor_twin.analysis.spectra import RunningSpectrum, amplitude_spectrum, main_lobe_half_width

FS = 2048.0


def tone(f, amp, n, phase=0.7, fs=FS):
    return amp * np.cos(2 * np.pi * f * np.arange(n) / fs + phase)


def test_on_bin_tone_reads_its_amplitude():
    """Periodic Hann on a bin has no scalloping and no image leakage: exact up to round-off (1e-9),
    far inside the 0.1 % asked for; the static offset is removed by the detrend."""
    n, k = 4096, 100
    f = k * FS / n
    x = np.vstack([tone(f, 3e-5, n) + 1e-4, tone(f, 7e-6, n, phase=-2.0)])
    freqs, amp = amplitude_spectrum(x, FS)
    assert freqs.shape == (n // 2 + 1,) and freqs[k] == pytest.approx(f, rel=1e-12)
    assert np.all(np.argmax(amp, axis=1) == k)
    np.testing.assert_allclose(amp[:, k], [3e-5, 7e-6], rtol=1e-9)
    _, one = amplitude_spectrum(x[0], FS)          # 1-D input gives the same row
    np.testing.assert_allclose(one, amp[0], rtol=0, atol=1e-18)


def test_half_bin_tone_reads_the_hann_scalloping_loss():
    """Half-way between bins Hann reads sinc(0.5)/(1 - 0.25) = 0.84883 of the amplitude; with
    4096 samples the finite-length correction is O(1/n^2), so 1e-6."""
    n, k = 4096, 100
    _, amp = amplitude_spectrum(tone((k + 0.5) * FS / n, 2.0, n), FS)
    assert amp[k] == pytest.approx(2.0 * np.sinc(0.5) / 0.75, rel=1e-6)
    assert amp[k + 1] == pytest.approx(amp[k], rel=1e-6)


def test_dc_and_boxcar_scaling():
    """Without detrend the DC bin reads the mean (not doubled); a boxcar window reads an on-bin
    tone exactly too (round-off, 1e-12)."""
    n = 1000
    x = 2.5 + tone(50 * FS / n, 1.0, n)
    _, amp = amplitude_spectrum(x, FS, detrend=None)
    assert amp[0] == pytest.approx(2.5, rel=1e-12)
    _, box = amplitude_spectrum(x, FS, window="boxcar")
    assert box[50] == pytest.approx(1.0, rel=1e-12) and box[0] < 1e-12


def test_main_lobe_half_widths():
    """Known nulls of the window transforms, found on a 1/64-bin grid."""
    assert main_lobe_half_width("boxcar") == 1.0
    assert main_lobe_half_width("hann") == 2.0
    assert main_lobe_half_width("hamming") == 2.0
    assert main_lobe_half_width("blackman") == 3.0


def test_running_spectrum_tone_on_a_bin_in_every_frame():
    """Length 1000 (not a power of two), 50 % overlap: each frame holds whole periods of the bin-37
    tone, so each reads it exactly (1e-9), whatever the phase at the frame start."""
    L, k = 1000, 37
    f = k * FS / L
    rs = RunningSpectrum(L, 0.5, "hann", FS)
    n = 10_000
    out = rs.push(np.vstack([tone(f, 1.0, n), tone(f, 0.2, n, phase=1.3)]))
    assert [t for t, _ in out] == list(range(L - 1, n, 500))
    assert rs.freqs_hz[k] == pytest.approx(f, rel=1e-12)
    for _, amp in out:
        assert amp.shape == (2, L // 2 + 1)
        assert np.all(np.argmax(amp, axis=1) == k)
        np.testing.assert_allclose(amp[:, k], [1.0, 0.2], rtol=1e-9)


@pytest.mark.parametrize("length, overlap", [(1000, 0.5), (256, 0.0), (100, 0.95), (7, 0.3)])
def test_running_spectrum_does_not_depend_on_block_sizes(length, overlap):
    """Random noise cut into blocks of random sizes (0, 1, and longer than a frame) gives the same
    frames as one push: same samples, so equal up to FFT round-off (1e-12); the buffer always
    holds less than one frame."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3, 5000))
    ref = RunningSpectrum(length, overlap, fs=FS).push(x)
    rs = RunningSpectrum(length, overlap, fs=FS)
    cuts = np.sort(rng.integers(0, x.shape[1], 40))
    cuts = np.r_[0, cuts[:5], cuts[5], cuts[5] + 1, cuts[6:], x.shape[1]]   # incl. 0 and 1
    got = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        got += rs.push(x[:, a:b])
        assert rs.buffered < length
    assert len(got) == len(ref) == (5000 - length) // rs.hop + 1
    assert rs.hop == max(1, length - round(overlap * length))
    for (t1, a1), (t2, a2) in zip(got, ref):
        assert t1 == t2
        np.testing.assert_allclose(a1, a2, rtol=0, atol=1e-12)


def test_running_spectrum_reset_restarts_the_stream():
    rs = RunningSpectrum(64, 0.0, fs=FS)
    assert rs.push(np.zeros((2, 100)))[0][0] == 63
    with pytest.raises(ValueError, match="block: got 3 channels"):
        rs.push(np.zeros((3, 10)))
    rs.reset()
    assert rs.buffered == 0
    out = rs.push(np.zeros((3, 64)))                # indices restart, channel count may change
    assert [t for t, _ in out] == [63] and out[0][1].shape == (3, 33)


@pytest.mark.parametrize("kwargs, name", [
    (dict(length=1), "length"), (dict(length=0), "length"), (dict(length=2.5), "length"),
    (dict(length=True), "length"), (dict(length="64"), "length"),
    (dict(overlap=-0.1), "overlap"), (dict(overlap=0.96), "overlap"),
    (dict(overlap=float("nan")), "overlap"), (dict(window="nope"), "window"),
    (dict(fs=0.0), "fs"), (dict(fs=-5.0), "fs"), (dict(fs=float("inf")), "fs"),
    (dict(detrend="quadratic"), "detrend"),
])
def test_bad_parameters_raise_naming_the_parameter(kwargs, name):
    args = dict(length=64, overlap=0.5, window="hann", fs=FS) | kwargs
    value = re.escape(repr(kwargs[name]))
    with pytest.raises(ValueError, match=rf"^{name}: got {value}; expected"):
        RunningSpectrum(args.pop("length"), **args)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="block: got shape"):
        RunningSpectrum(64).push(np.zeros(100))
    with pytest.raises(ValueError, match="x: got shape"):
        amplitude_spectrum(np.zeros((2, 2, 8)), FS)
    with pytest.raises(ValueError, match="window: got 'nope'"):
        amplitude_spectrum(np.zeros(8), FS, window="nope")
