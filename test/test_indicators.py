"""Nonlinearity indicators: harmonic content, Poincare classification, 0-1 test, severity zones."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rotor_twin.analysis import indicators as ind
from rotor_twin.analysis.orders import order_amplitudes, orbit_major_semi_axis

FS = 2048.0
GOLDEN = (math.sqrt(5) - 1) / 2          # the "most irrational" frequency ratio


def keyphasor(duration=4.0, f0=39.0, ramp=1.0, phi0=0.3):
    """Time (s) and shaft angle (rad) of a speed ramp f0 + ramp t (Hz): not whole revolutions."""
    t = np.arange(int(duration * FS)) / FS
    return t, phi0 + 2 * np.pi * (f0 * t + 0.5 * ramp * t ** 2)


# noise of std SIGMA on m samples gives each fitted order amplitude an error of std
# SIGMA sqrt(2/m) = 1.6e-4 for m = 8192: the tolerances below are > 6 of those
SIGMA = 0.01


def noisy(x, seed=0):
    return x + SIGMA * np.random.default_rng(seed).normal(size=x.shape)


def test_pure_tone_order_amplitude_and_harmonic_ratio():
    """1X of amplitude 1 through a ramp with noise: A_1 within 0.1 %, harmonic ratio < 1e-3
    (expected sqrt(4 * 2 SIGMA^2 / m) = 3e-4 from the noise alone)."""
    t, phi = keyphasor()
    amp, _ = order_amplitudes(noisy(np.cos(phi + 0.4)), phi, (1, 2, 3, 4, 5))
    assert amp[0] == pytest.approx(1.0, rel=1e-3)
    assert ind.harmonic_ratio(amp) < 1e-3


def test_harmonic_mix_and_subharmonic_ratio():
    """A1 = 1, A2 = 0.3, A3 = 0.1, A5 = 0.05 and a 0.5X of 0.25, with noise: both ratios within
    0.5 % (noise gives ~0.05 %)."""
    t, phi = keyphasor()
    x = (np.cos(phi) + 0.3 * np.cos(2 * phi + 1) + 0.1 * np.cos(3 * phi - 2)
         + 0.05 * np.cos(5 * phi + 0.5) + 0.25 * np.cos(0.5 * phi + 2.2))
    amp, _ = order_amplitudes(noisy(x), phi, (0.5, 1, 2, 3, 4, 5))
    assert ind.harmonic_ratio(amp[1:]) == pytest.approx(math.sqrt(0.3 ** 2 + 0.1 ** 2 + 0.05 ** 2),
                                                        rel=5e-3)
    assert ind.subharmonic_ratio(amp[0], amp[1]) == pytest.approx(0.25, rel=5e-3)
    # per channel: order_amplitudes of (m, 2) gives (2, K), the ratio one value per channel
    amp2, _ = order_amplitudes(np.column_stack([x, 2 * np.cos(phi)]), phi, (1, 2, 3, 4, 5))
    hr = ind.harmonic_ratio(amp2)
    assert hr.shape == (2,) and hr[1] < 1e-12


def test_nonsynchronous_fraction():
    """1X, 2X, 3X at 2375 rpm (off-bin) plus a 0.43X whirl of 0.2: its share of the variance is
    0.02 / 0.57 = 3.51 %. Hann leakage outside the +-2-bin bands is at most 9e-4 of each
    harmonic's power, i.e. 0.55 * 9e-4 / 0.57 = 8.7e-4 added, +2.5 % of 3.51 % (+2.05 % measured):
    3 % relative. A purely synchronous signal reads < 1e-3 (same bound; 7.5e-4 measured)."""
    fr = 2375 / 60
    t = np.arange(8192) / FS
    sync = (np.cos(2 * np.pi * fr * t) + 0.3 * np.cos(4 * np.pi * fr * t + 1)
            + 0.1 * np.cos(6 * np.pi * fr * t + 2))
    whirl = 0.2 * np.cos(2 * np.pi * 0.43 * fr * t)
    expected = 0.02 / (0.5 + 0.045 + 0.005 + 0.02)
    nsf = ind.nonsynchronous_fraction(np.vstack([sync + whirl + 5.0, sync]), FS, fr)
    assert nsf[0] == pytest.approx(expected, rel=3e-2)
    assert 0 <= nsf[1] < 1e-3
    # white noise: the 10 bands of 5 bins hold 50 of 4097 bins, so 1 - 50/4097 (+-0.01 for the
    # scatter of 50 bins' power)
    noise = np.random.default_rng(2).normal(size=8192)
    assert ind.nonsynchronous_fraction(noise, FS, fr) == pytest.approx(1 - 50 / 4097, abs=1e-2)
    with pytest.raises(ValueError, match="tol_hz"):
        ind.nonsynchronous_fraction(sync[:128], FS, fr)     # 16 Hz bins: +-32 Hz bands overlap


def test_poincare_section_interpolates_at_each_revolution():
    """x = cos phi + 0.3 cos(phi/2) at phi = 2 pi j is 1.3, 0.7, 1.3, ...; linear interpolation
    errs by at most dphi^2/8 max|x''| with x'' <= 1.075 (bound 2.1e-3 here)."""
    t, phi = keyphasor()
    x = np.cos(phi) + 0.3 * np.cos(phi / 2)
    y = np.sin(phi) + 0.3 * np.sin(phi / 2)
    pts = ind.poincare_section(x, y, phi)
    j = np.arange(np.floor(phi[0] / (2 * np.pi)) + 1, np.floor(phi[-1] / (2 * np.pi)) + 1)
    assert pts.shape == (j.size, 2)
    exact = np.column_stack([1 + 0.3 * np.cos(np.pi * j), 0.3 * np.sin(np.pi * j)])
    bound = np.max(np.diff(phi)) ** 2 / 8 * 1.075
    assert np.max(np.abs(pts - exact)) <= bound
    # several revolutions within one sample step: all returned, in order
    phi_fast = np.array([0.1, 5 * np.pi, 9.5 * np.pi])
    fast = ind.poincare_section(phi_fast, np.zeros(3), phi_fast)
    np.testing.assert_allclose(fast[:, 0], [2 * np.pi, 4 * np.pi, 6 * np.pi, 8 * np.pi], rtol=1e-12)


def orbit(phi, ratio, amp2=0.3):
    return (np.cos(phi) + amp2 * np.cos(ratio * phi), np.sin(phi) + amp2 * np.sin(ratio * phi))


@pytest.mark.parametrize("ratio, label", [(2.0, "period-1"), (0.5, "period-2"),
                                          (1 / 3, "period-3"), (5 / 8, "period-8")])
def test_periodic_orbits_are_period_n(ratio, label):
    """A component at ratio p/q of the speed repeats every q revolutions; the interpolation error
    (2e-3 of the orbit) is well inside tol = 1e-2."""
    t, phi = keyphasor()
    x, y = orbit(phi, ratio)
    size = orbit_major_semi_axis(x, y)
    c = ind.classify_period(ind.poincare_section(x, y, phi), orbit_size=size)
    assert c.label == label and c.period == int(label.split("-")[1])
    assert c.repeat_error[-1] <= 1e-2 and all(e > 1e-2 for e in c.repeat_error[:-1])
    if label == "period-2":                      # points 0.6 apart: RMS 0.3 from the centroid
        assert c.dispersion == pytest.approx(0.3 / size, rel=1e-2)


@pytest.mark.parametrize("ratio", [GOLDEN, math.sqrt(2)])
def test_incommensurate_tones_are_quasi_periodic(ratio):
    """1X plus a tone at an irrational ratio: the section is a circle of radius 0.3 around
    (1, 0); no period up to 8 (the closest return, 8 x golden, is 0.08 of the orbit away)."""
    t, phi = keyphasor(duration=8.0, ramp=0.0)
    x, y = orbit(phi, ratio)
    c = ind.classify_period(ind.poincare_section(x, y, phi), orbit_size=orbit_major_semi_axis(x, y))
    assert c.label == "quasi-periodic" and c.period is None
    assert c.k_01 < 0.2 and min(c.repeat_error) > 1e-2
    assert c.correlation_dimension == pytest.approx(1.0, abs=0.15)     # points on a curve


def duffing(forcing, periods=300, transient=100, per_period=16):
    """x'' + 0.25 x' - x + x^3 = forcing cos t, sampled per_period times per forcing period after
    a transient; returns t (the forcing phase, rad), x, x'. DOP853 at rtol 1e-8: the chaotic
    trajectory is not reproduced in detail by any tolerance, only its statistics matter."""
    def rhs(t, s):
        return [s[1], -0.25 * s[1] + s[0] - s[0] ** 3 + forcing * np.cos(t)]
    # half a step off the strobe instants, so that exactly `periods` crossings are interpolated
    t = 2 * np.pi * (np.arange(transient * per_period, (transient + periods) * per_period) - 0.5) \
        / per_period
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.1, 0.0], method="DOP853", t_eval=t, rtol=1e-8,
                    atol=1e-10)
    assert sol.success
    return t, sol.y[0], sol.y[1]


@pytest.fixture(scope="module")
def chaotic():
    return duffing(0.4)


@pytest.fixture(scope="module")
def periodic():
    return duffing(0.2)


def test_chaotic_duffing_is_chaotic(chaotic):
    """The strobed Duffing attractor: no period, K > 0.8 (0.997 measured)."""
    t, x, v = chaotic
    pts = ind.poincare_section(x, v, t)
    assert pts.shape == (300, 2)
    c = ind.classify_period(pts, orbit_size=orbit_major_semi_axis(x, v))
    assert c.label == "chaotic" and c.k_01 > 0.8
    assert ind.chaos_01_test(pts[:, 0]) > 0.8 and ind.chaos_01_test(pts[:, 1], seed=7) > 0.8
    assert ind.poincare_dispersion(pts, orbit_major_semi_axis(x, v)) > 0.1


def test_periodic_duffing_is_regular(periodic):
    """Forcing 0.2: a period-1 limit cycle. Strobed it is constant up to integrator round-off
    (which the 0-1 test alone would read as noise); sampled 16 times per period it is periodic
    and non-trivial. K = 0 (constant series) and |K| < 0.2 (-0.004 measured)."""
    t, x, v = periodic
    pts = ind.poincare_section(x, v, t)
    c = ind.classify_period(pts, orbit_size=orbit_major_semi_axis(x, v))
    assert c.label == "period-1" and c.repeat_error[0] < 1e-6
    assert ind.chaos_01_test(pts[:, 0]) == 0.0 and ind.chaos_01_test(pts[:, 1]) == 0.0
    assert abs(ind.chaos_01_test(x)) < 0.2
    assert abs(ind.chaos_01_test(np.cos(2 * np.pi * 0.1234 * np.arange(500)))) < 0.2


def test_chaos_01_test_reads_noise_as_chaos_and_checks_inputs():
    """The test cannot tell noise from chaos (both K ~ 1): measurement noise must be kept out of
    the sections it is used on."""
    assert ind.chaos_01_test(np.random.default_rng(4).normal(size=400)) > 0.8
    with pytest.raises(ValueError, match="series"):
        ind.chaos_01_test(np.zeros(20))
    with pytest.raises(ValueError, match="c_values"):
        ind.chaos_01_test(np.arange(100.0), c_values=[0.0, 1.0])


def test_too_few_points_are_undetermined():
    pts = np.random.default_rng(5).normal(size=(40, 2))
    c = ind.classify_period(pts, orbit_size=1.0)
    assert c.label == "undetermined" and len(c.repeat_error) == 8 and math.isnan(c.k_01)


def test_severity_zones_at_and_across_the_limits():
    """A boundary value belongs to the worse zone; 1e-9 below it to the better one."""
    zones = ind.SeverityZones()
    assert zones.velocity_rms_m_s == (2.8e-3, 7.1e-3, 18e-3)
    for b, (below, at) in zip(zones.velocity_rms_m_s, ["AB", "BC", "CD"]):
        assert ind.severity(0.0, b * (1 - 1e-9)).zone == below
        assert ind.severity(0.0, b).zone == at
    assert ind.severity(0.0, 0.0).zone == "A" and ind.severity(0.0, 1.0).zone == "D"
    s = ind.severity(40e-6, 3e-3)
    assert (s.zone, s.displacement_zone, s.level, s.displacement_pp_m) == ("B", None, ind.OK, 40e-6)
    dz = ind.SeverityZones(displacement_pp_m=(25e-6, 50e-6, 80e-6))
    s = ind.severity(60e-6, 3e-3, dz)                # displacement worse than velocity
    assert (s.zone, s.velocity_zone, s.displacement_zone, s.level) == ("C", "B", "C", ind.WARN)
    assert ind.severity(80e-6, 1e-3, dz).level == ind.ERROR
    with pytest.raises(ValueError, match="velocity_rms_m_s"):
        ind.SeverityZones(velocity_rms_m_s=(7.1e-3, 2.8e-3, 18e-3))
    with pytest.raises(ValueError, match="velocity_rms_m_s"):
        ind.severity(0.0, -1.0)


@pytest.mark.parametrize("f, n", [(50.0, 2048), (50.37, 3001)])
def test_velocity_rms_of_a_50_hz_sine(f, n):
    """4.5 mm/s amplitude: RMS 4.5/sqrt(2) mm/s within 0.5 %, on and off a bin, with a 3 Hz
    component ten times larger and a 1015 Hz one (both outside 10-1000 Hz, more than a Hann main
    lobe from the edges) that must not count."""
    t = np.arange(n) / FS
    v = 4.5e-3 * np.sin(2 * np.pi * f * t + 0.2)
    out = 45e-3 * np.sin(2 * np.pi * 3 * t) + 4.5e-3 * np.sin(2 * np.pi * 1015 * t)
    assert ind.velocity_rms_band(v + out, FS) == pytest.approx(4.5e-3 / math.sqrt(2), rel=5e-3)
    both = ind.velocity_rms_band(np.vstack([v, 2 * v]), FS, window="boxcar")
    assert both == pytest.approx(np.array([1, 2]) * 4.5e-3 / math.sqrt(2), rel=5e-3)


def test_velocity_from_displacement():
    """Beyond 10 % of the block from its ends the derivative is within 2e-4 of the amplitude
    (measured 1.3e-5 on a bin, 6.7e-5 off it: ringing of the small kink left at the block wrap);
    the band RMS within 0.5 % (the window hides the ends); a pure drift gives its slope (1e-6)."""
    n = 4096
    t = np.arange(n) / FS
    for f in (50.0, 50.37):
        d = 10e-6 * np.sin(2 * np.pi * f * t + 0.4) + 3e-6 + 2e-6 * t
        v = ind.velocity_from_displacement(d, FS)
        exact = 2 * np.pi * f * 10e-6 * np.cos(2 * np.pi * f * t + 0.4) + 2e-6
        err = np.abs(v - exact)[n // 10: -n // 10] / (2 * np.pi * f * 10e-6)
        assert np.max(err) < 2e-4
        assert ind.velocity_rms_band(v, FS) == pytest.approx(2 * np.pi * f * 10e-6 / math.sqrt(2),
                                                             rel=5e-3)
    np.testing.assert_allclose(ind.velocity_from_displacement(1e-3 + 5e-6 * t, FS), 5e-6, rtol=1e-6)


def test_level_from_thresholds():
    assert [ind.level_from_thresholds(v, 1.0, 2.0) for v in (0.5, 1.0, 1.5, 2.0, 3.0)] == \
        [ind.OK, ind.WARN, ind.WARN, ind.ERROR, ind.ERROR]
    assert ind.level_from_thresholds(float("nan"), 1.0, 2.0) == ind.ERROR
    assert ind.level_from_thresholds(1.0, 1.0, 1.0) == ind.ERROR
    with pytest.raises(ValueError, match="warn, error"):
        ind.level_from_thresholds(0.0, 2.0, 1.0)
