"""Simulator node in-process: streams, continuity, parameter service, services, divergence, signals."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from rotor_twin.nodes.convert import msg_to_block  # noqa: E402
from rotor_twin.nodes.simulator import STREAMS, SimulatorNode  # noqa: E402


def wait_for(cond, timeout=30.0, what="condition"):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


class Harness:
    """A simulator and a listener node on a private context, spun by an executor thread."""

    def __init__(self, overrides):
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.sim = SimulatorNode(context=self.ctx, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        self.listener = rclpy.create_node("listener", context=self.ctx)
        self.blocks = {s: [] for s in STREAMS}
        self.monitor, self.clock, self.diag = [], [], []
        for s in STREAMS:
            self.listener.create_subscription(JointTrajectory, f"/rotor_twin/simulator/{s}",
                                              lambda m, s=s: self.blocks[s].append(msg_to_block(m)), 200)
        self.listener.create_subscription(JointState, "/rotor_twin/simulator/monitor", self.monitor.append,
                                          qos_profile_sensor_data)
        self.listener.create_subscription(Clock, "/clock", self.clock.append, 500)
        self.listener.create_subscription(DiagnosticArray, "/diagnostics", self.diag.append, 50)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.sim)
        self.ex.add_node(self.listener)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def call(self, srv_type, name, request, timeout=10.0):
        cli = self.listener.create_client(srv_type, name)
        assert cli.wait_for_service(timeout_sec=timeout), name
        fut = cli.call_async(request)
        wait_for(fut.done, timeout, name)
        return fut.result()

    def last_status(self):
        return {kv.key: kv.value for kv in self.diag[-1].status[0].values}, self.diag[-1].status[0]

    def close(self):
        self.sim.stop()
        self.ex.shutdown()
        self.thread.join(timeout=10)
        self.sim.destroy_node()
        self.listener.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def harness(ros_env):
    made = []

    def make(**overrides):
        h = Harness(overrides)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def _continuous(blocks, rate=2048.0):
    t0 = np.array([b.t0 for b in blocks])
    n = np.array([b.n for b in blocks])
    return np.allclose(np.diff(t0), n[:-1] / rate, atol=0.25 / rate)


def test_streams_are_continuous_and_self_describing(harness):
    h = harness(speed_rpm=2000.0, speed_factor=1.0, reduced=True)
    wait_for(lambda: len(h.blocks["sensors"]) >= 84, 60, "10.5 s of sim time")   # 84 x 256 / 2048 s
    for s in STREAMS:
        b = h.blocks[s]
        assert len(b) >= 80, s
        assert _continuous(b), f"{s}: gap or overlap between blocks"
        assert b[0].n == 256 and b[0].rate_hz() == pytest.approx(2048.0)
    assert set(h.blocks["dofs"][0].fields) == {"positions", "velocities", "accelerations"}
    assert set(h.blocks["bearing_loads"][0].fields) == {"effort"}
    assert h.blocks["dofs"][0].names[:2] == ["n1_x", "n1_y"] and len(h.blocks["dofs"][0].names) == 60
    sens = h.blocks["sensors"][-1]
    assert sens.names[-2:] == ["keyphasor_angle", "keyphasor_speed"]
    np.testing.assert_allclose(sens.fields["positions"][-1], 2000.0 * np.pi / 30, rtol=1e-12)
    # the monitor stream and /clock follow at 256 Hz; the clock does not go backwards
    assert len(h.monitor) > 100 and len(h.clock) > 100
    ck = np.array([c.clock.sec + c.clock.nanosec * 1e-9 for c in h.clock])
    assert np.all(np.diff(ck) > 0)
    wait_for(lambda: h.diag, 5, "diagnostics")
    values, st = h.last_status()
    assert st.name == "rotor_twin/simulator: solver"
    # paced in real time: the achieved factor over the last 64 blocks (8 s), within 2 %
    assert float(values["speed_factor_achieved"]) == pytest.approx(1.0, rel=0.02), values


def test_support_and_clearance_change_mid_run_without_gap(harness):
    h = harness(speed_rpm=2000.0, speed_factor=4.0, reduced=True)
    wait_for(lambda: len(h.blocks["dofs"]) >= 4, 30, "first blocks")
    r = h.sim.set_parameters_atomically([Parameter("support", value="combined"), Parameter("clearance_um", value=5.0)])
    assert r.successful, r.reason
    wait_for(lambda: h.sim.sim.support.value == "combined", 10, "support switched")
    n_switch = len(h.blocks["dofs"])
    wait_for(lambda: len(h.blocks["dofs"]) >= n_switch + 4, 30, "blocks after the switch")
    b = h.blocks["dofs"]
    assert _continuous(b)
    sc = np.concatenate([x.fields["positions"][56] for x in b[-2:]])    # sc1_x: moves only with the SC
    assert np.ptp(sc) > 0
    assert h.sim.sim.rig.bearing.clearance == pytest.approx(5e-6)
    assert "support=combined" in h.sim.last_change and "clearance_um=5.0" in h.sim.last_change


def test_bad_values_are_refused_with_a_reason_and_nothing_applied(harness):
    h = harness(speed_factor=0.0, reduced=True)
    r = h.sim.set_parameters_atomically([Parameter("clearance_um", value=5.0), Parameter("support", value="both")])
    assert not r.successful and "support" in r.reason and "'bearing', 'combined'" in r.reason
    assert h.sim.get_parameter("clearance_um").value == pytest.approx(10.0)
    time.sleep(0.3)          # let a block boundary pass; nothing may have been applied
    assert h.sim.sim.rig.bearing.clearance == pytest.approx(10e-6)
    r = h.sim.set_parameters([Parameter("clearance_um", value=250.0)])[0]
    assert not r.successful and "clearance_um" in r.reason
    r = h.sim.set_parameters([Parameter("block_length", value=512)])[0]
    assert not r.successful and "block_length" in r.reason
    r = h.sim.set_parameters([Parameter("speed_factor", value=float("nan"))])[0]
    assert not r.successful


def test_pause_and_reset_services(harness):
    h = harness(speed_rpm=2000.0, speed_factor=1.0, reduced=True)
    wait_for(lambda: len(h.blocks["sensors"]) >= 2, 30, "first blocks")
    assert h.call(SetBool, "/rotor_twin/simulator/pause", SetBool.Request(data=True)).success
    time.sleep(0.3)
    n = len(h.blocks["sensors"])
    time.sleep(0.6)
    assert len(h.blocks["sensors"]) <= n + 1              # at most the block in flight
    assert h.call(SetBool, "/rotor_twin/simulator/pause", SetBool.Request(data=False)).success
    wait_for(lambda: len(h.blocks["sensors"]) >= n + 3, 30, "blocks after resume")
    assert _continuous(h.blocks["sensors"])              # a pause stops time, it makes no gap
    assert h.call(Trigger, "/rotor_twin/simulator/reset", Trigger.Request()).success
    wait_for(lambda: "reset" in h.sim.last_change, 10, "reset applied")


def test_divergence_reports_error_and_the_node_keeps_serving(harness, tmp_path):
    src = Path(__file__).resolve().parent.parent / "config"
    text = (src / "rig.yaml").read_text().replace("max_penetration_um: 100", "max_penetration_um: 0.5")
    (tmp_path / "rig.yaml").write_text(text)
    (tmp_path / "sc_dynamic_stiffness.csv").write_text((src / "sc_dynamic_stiffness.csv").read_text())
    # no weight, no unbalance: the journals float in the clearance, no ball is touched
    h = harness(rig_file=str(tmp_path / "rig.yaml"), gravity=False, unbalance_g_mm=0.0, speed_rpm=1000.0,
                speed_factor=0.0, reduced=True)
    wait_for(lambda: len(h.blocks["sensors"]) >= 1, 30, "first block")
    assert h.sim.set_parameters([Parameter("gravity", value=True)])[0].successful   # weight: 1.5 um > 0.5
    wait_for(lambda: h.sim.error is not None, 30, "divergence")
    h.sim.publish_diagnostics()
    wait_for(lambda: h.diag and h.diag[-1].status[0].level == b"\x02", 10, "ERROR diagnostics")
    assert "bearing" in h.diag[-1].status[0].message and "t = " in h.diag[-1].status[0].message
    # still serving: parameters and reset bring it back
    assert h.sim.set_parameters([Parameter("gravity", value=False)])[0].successful
    assert h.call(Trigger, "/rotor_twin/simulator/reset", Trigger.Request()).success
    n = len(h.blocks["sensors"])
    wait_for(lambda: h.sim.error is None and len(h.blocks["sensors"]) > n + 2, 30, "running again")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_shut_down_cleanly(ros_env, sig):
    env = dict(os.environ)
    p = subprocess.Popen([sys.executable, "-m", "rotor_twin.nodes.simulator", "--ros-args", "-p", "reduced:=true",
                          "-p", "speed_rpm:=1500.0"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node("watch", context=ctx)
        got = []
        node.create_subscription(JointTrajectory, "/rotor_twin/simulator/sensors", got.append, 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        t0 = time.monotonic()
        while not got and time.monotonic() - t0 < 60:
            ex.spin_once(timeout_sec=0.1)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        assert got, "no block from the simulator process"
        p.send_signal(sig)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "Traceback" not in err
