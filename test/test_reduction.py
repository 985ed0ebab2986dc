"""Craig-Bampton reduced model against the full model (nonlinear, contacts active)."""
from __future__ import annotations

import numpy as np
import pytest

from rotor_twin.analysis.orders import order_amplitudes
from rotor_twin.core.solver import Simulation


def _response(rig, support, speed_rpm, reduced):
    sim = Simulation(rig, support, speed_rpm=speed_rpm, reduced=reduced)
    sim.advance(2048)
    s = sim.advance(1024)
    d = 4 * rig.disk.node
    b = 4 * rig.bearing_nodes[0]
    x = s.q[:, [d, d + 1, b, b + 1]]
    amp, _ = order_amplitudes(x, s.shaft_angle, (1, 2, 3, 4, 5))
    return np.ptp(x, axis=0), amp


@pytest.mark.parametrize("support", ["bearing", "combined"])
@pytest.mark.parametrize("speed_rpm", [1500.0, 2375.0, 2600.0])
def test_reduced_matches_full(rig, support, speed_rpm):
    pp_f, amp_f = _response(rig, support, speed_rpm, False)
    pp_r, amp_r = _response(rig, support, speed_rpm, True)
    # 1 % (the bar) on orbit peak-to-peak at disk and bearing 1 (x, y) and on each of
    # 1X..5X there, relative to itself. Measured with the default 10 kHz cutoff: at most 0.6 %
    # (5X at bearing 1 in combined support, 2600 rpm); with 3 kHz it would be 2.4 %.
    np.testing.assert_allclose(pp_r, pp_f, rtol=1e-2)
    np.testing.assert_allclose(amp_r, amp_f, rtol=1e-2)
