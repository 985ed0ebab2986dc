"""Print the measured validation errors quoted in README.md (python scripts/validation_figures.py)."""
import math, numpy as np, scipy.optimize, dataclasses
from rotor_twin.core.rig import load_rig
from rotor_twin.core.solver import Simulation, OUTPUT_RATE
from rotor_twin.analysis.orders import order_amplitudes
rig = load_rig()
# SC free decay
r = rig.with_values(gravity=0.0, unbalance=0.0, clearance=90e-6)
sim = Simulation(r, "combined"); q = np.zeros(60); q[56] = 1e-6; sim.set_state(q, np.zeros(60))
s = sim.advance(1024); x, t = s.q[40:, 56], s.t[40:]
f = lambda t, A, sg, wd, p: A*np.exp(-sg*t)*np.cos(wd*t+p)
(A, sg, wd, p), _ = scipy.optimize.curve_fit(f, t, x, p0=[1e-6, 27, 1787, 0])
fn = math.hypot(sg, wd)/2/math.pi; xi = sg/math.hypot(sg, wd)
print(f"SC decay: fn {fn:.4f} Hz ({(fn/284.4-1)*100:+.3f} %), xi {xi:.6f} ({(xi/0.015-1)*100:+.3f} % vs 0.015)")
# energy
r = rig.with_values(gravity=0.0, unbalance=0.0); r = r.replace(squirrel_cage=dataclasses.replace(r.squirrel_cage, damping=0.0))
for prop in ("modal", "dense"):
    sim = Simulation(r, "combined", linear_bearing_stiffness=2e7, rayleigh=(0, 0), propagator=prop)
    rng = np.random.default_rng(1); q0 = np.zeros(60); q0[:56] = 1e-5*rng.standard_normal(56); sim.set_state(q0, np.zeros(60))
    S = sim.system; K = S.stiffness(0.0)
    E = lambda: 0.5*sim.z[60:120]@S.M@sim.z[60:120] + 0.5*sim.z[:60]@K@sim.z[:60]
    e0 = E(); sim.run_steps(100000); print(f"energy drift over 1e5 steps ({prop}): {abs(E()-e0)/e0:.2e}")
# FRF
for sp in (1500.0, 2375.0, 3200.0):
    r = rig.with_values(gravity=0.0); sim = Simulation(r, "bearing", speed_rpm=sp, linear_bearing_stiffness=2e7)
    sim.advance(3072); w = sp*math.pi/30; n = int(round(round(0.5*w/2/math.pi)*2*math.pi/w*2048)); sm = sim.advance(n)
    S = sim.system; F = r.disk.unbalance*w**2*(S.unb_x - 1j*S.unb_y)
    Q = np.linalg.solve(S.stiffness(w) - w**2*S.M + 1j*w*(S.C + w*S.G), F)
    d = [28, 29, 12, 13]; amp, ph = order_amplitudes(sm.q[:, d], sm.shaft_angle, (1,))
    print(f"FRF {sp:.0f} rpm: amplitude error max {np.max(np.abs(amp[:,0]/np.abs(Q[d])-1))*100:.4f} %, phase error max {np.max(np.abs(np.angle(np.exp(1j*(ph[:,0]-np.angle(Q[d]))))))*1e3:.3f} mrad")
# convergence
for ratio in (0.63, 1.0, 1.09):
    res = {}
    for k in (18, 36, 81, 162):
        sim = Simulation(rig, "bearing", speed_rpm=ratio*2375, dt=1/(OUTPUT_RATE*k)); sim.advance(2048); s = sim.advance(512)
        res[k] = s.q[:, [28, 29]]
    ref = res[162]; pp = np.ptp(ref, axis=0).max()
    print(f"dt convergence at {ratio} x 2375 rpm: " + ", ".join(f"{1/(2048*k):.2e} s: {np.max(np.abs(res[k]-ref))/pp*100:.3f} %" for k in (18, 36, 81)))
# reduced vs full
for sup in ("bearing", "combined"):
    for sp in (1500.0, 2375.0, 2600.0):
        out = []
        for red in (False, True):
            sim = Simulation(rig, sup, speed_rpm=sp, reduced=red); sim.advance(2048); s = sim.advance(1024)
            x = s.q[:, [28, 29, 12, 13]]; out.append((np.ptp(x, axis=0), order_amplitudes(x, s.shaft_angle, (1, 2, 3, 4, 5))[0]))
        print(f"reduced vs full {sup} {sp:.0f} rpm: orbit p-p {np.max(np.abs(out[1][0]/out[0][0]-1))*100:.3f} %, 1X..5X {np.max(np.abs(out[1][1]/out[0][1]-1))*100:.3f} %")
