"""Simulator node: advances the coupled rotor-SC model in real time and publishes its streams.

Topics (msg_docs/ has one page each): ``~/dofs``, ``~/bearing_loads``, ``~/support``,
``~/sensors`` (blocks, trajectory_msgs/JointTrajectory), ``~/monitor`` (sensor_msgs/JointState at
the monitor rate), ``/clock`` (sim time), ``~/diagnostics`` and ``/diagnostics``. Parameters are
the parameter service (``ros2 param set /rotor_twin/simulator support combined``); services
``~/reset`` (std_srvs/Trigger) and ``~/pause`` (std_srvs/SetBool).

The stepping runs in a thread of its own: it takes the changes accepted by the parameter
callback at the next block boundary, advances the core one block, plays the monitor samples and
/clock out over the block's wall time, then publishes the block streams (like a DAQ that hands
over a finished block). The executor thread serves parameters, services and diagnostics.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, qos_profile_sensor_data
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from ..core.rig import RigConfigError, load_rig
from ..core.sensors import stream_arrays, stream_layout
from ..core.solver import Simulation, SolverDivergence
from .convert import BlockWriter, joint_state, status, time_msg
from .lifecycle import run_node

STREAMS = ("dofs", "bearing_loads", "support", "sensors")
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


@dataclass(frozen=True)
class Param:
    """One parameter: declared once with its type, default, description, range or choices."""

    name: str
    default: object
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, description=self.description, read_only=self.read_only)
        if isinstance(self.default, bool):
            d.type = ParameterType.PARAMETER_BOOL
        elif isinstance(self.default, int):
            d.type = ParameterType.PARAMETER_INTEGER
            if self.low is not None:
                d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=0)]
        elif isinstance(self.default, float):
            d.type = ParameterType.PARAMETER_DOUBLE
            if self.low is not None:
                d.floating_point_range = [FloatingPointRange(from_value=float(self.low), to_value=float(self.high),
                                                             step=0.0)]
        else:
            d.type = ParameterType.PARAMETER_STRING
        if self.choices:
            d.additional_constraints = "one of: " + ", ".join(map(str, self.choices))
        return d

    def check(self, value) -> str | None:
        """None if ``value`` is allowed, else the reason (names the parameter and what is allowed)."""
        if self.choices is not None and value not in self.choices:
            return f"{self.name}: {value!r} is not allowed; expected one of {', '.join(map(repr, self.choices))}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name}: {value!r} is not allowed; expected a finite number"
        if self.low is not None and not (self.low <= value <= self.high):
            return f"{self.name}: {value!r} is out of range; allowed [{self.low:g}, {self.high:g}]"
        return None


def parameters(rig) -> list[Param]:
    """The simulator's parameters; run-time values default to the rig file's."""
    return [
        Param("support", "bearing", "support form: 'bearing' (ball bearings on the frame) or 'combined' "
              "(ball bearings in squirrel cages)", choices=("bearing", "combined")),
        Param("clearance_um", rig.bearing.clearance * 1e6, "bearing radial clearance in um", 0.0, 100.0),
        Param("speed_rpm", 0.0, "target spin speed in rpm", 0.0, 12000.0),
        Param("speed_ramp_rpm_s", 0.0, "rate towards speed_rpm in rpm/s (0: step change)", 0.0, 20000.0),
        Param("unbalance_g_mm", rig.disk.unbalance * 1e6, "disk unbalance m*e in g mm", 0.0, 10000.0),
        Param("gravity", rig.gravity > 0, "gravity on (9.80665 m/s^2 in -y) or off"),
        Param("speed_factor", 1.0, "simulated seconds per wall second: 1 real time, 0 as fast as possible",
              0.0, 1000.0),
        Param("output_rate_hz", 2048, "sample rate of every stream in Hz (start-up only)", 2048, 2048,
              read_only=True),
        Param("block_length", 256, "samples per block message (start-up only)", 16, 8192, read_only=True),
        Param("monitor_rate_hz", 256.0, "rate of the JointState monitor stream in Hz; the output rate is "
              "divided by a whole number (start-up only)", 1.0, 2048.0, read_only=True),
        Param("reduced", False, "Craig-Bampton reduced model instead of the full one (start-up only)",
              read_only=True),
        Param("rig_file", "", "rig YAML file; empty: the package's config/rig.yaml (start-up only)", read_only=True),
    ]


class SimulatorNode(Node):
    """The twin's simulator: parameters, streams, pacing, diagnostics."""

    def __init__(self, **kwargs):
        super().__init__("simulator", namespace=kwargs.pop("namespace", "rotor_twin"), **kwargs)
        self.declare_parameter("rig_file", "", ParameterDescriptor(
            description="rig YAML file; empty: the package's config/rig.yaml (start-up only)", read_only=True))
        rig_file = self.get_parameter("rig_file").value
        rig = load_rig(rig_file or None)
        self.params = {p.name: p for p in parameters(rig)}
        for p in self.params.values():
            if p.name != "rig_file":
                self.declare_parameter(p.name, p.default, p.descriptor())
        v = {name: self.get_parameter(name).value for name in self.params}
        for name, value in v.items():
            reason = self.params[name].check(value)
            if reason:
                raise ValueError(reason)
        self.rig = rig.with_values(clearance=v["clearance_um"] * 1e-6, unbalance=v["unbalance_g_mm"] * 1e-6,
                                   gravity=9.80665 if v["gravity"] else 0.0)
        self.block = int(v["block_length"])
        self.rate = float(v["output_rate_hz"])
        self.monitor_every = max(1, int(round(self.rate / v["monitor_rate_hz"])))
        self.sim = Simulation(self.rig, v["support"], speed_rpm=v["speed_rpm"], output_rate=self.rate,
                              reduced=bool(v["reduced"]))
        self.sim.set_speed(v["speed_rpm"], 0.0)
        self.speed_factor = float(v["speed_factor"])
        self.layout = stream_layout(self.rig)

        stream_qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.pubs = {s: self.create_publisher(JointTrajectory, f"~/{s}", stream_qos) for s in STREAMS}
        self.writers = {s: BlockWriter(self.layout[s], self.rate) for s in STREAMS}
        self.monitor_pub = self.create_publisher(JointState, "~/monitor", qos_profile_sensor_data)
        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.diag_pubs = [self.create_publisher(DiagnosticArray, "~/diagnostics", 10),
                          self.create_publisher(DiagnosticArray, "/diagnostics", 10)]
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)
        self.add_on_set_parameters_callback(self._on_set)

        self._lock = threading.Lock()
        self._pending: list = []           # (name, value) accepted, applied at the next block
        self._reset_requested = False
        self.paused = False
        self.error: str | None = None
        self.overruns = 0
        self.blocks = 0
        self.last_change = "start"
        self._history: deque = deque(maxlen=64)    # (wall, sim time) at block ends
        self._stop = threading.Event()
        self._wake = threading.Event()
        self.create_timer(1.0, self.publish_diagnostics)
        self._thread = threading.Thread(target=self._run, name="rotor_twin_stepping", daemon=True)
        self._thread.start()
        self.get_logger().info(f"simulating rig '{self.rig.name}', support {v['support']}, "
                               f"{v['speed_rpm']:g} rpm, speed factor {self.speed_factor:g}")

    # --- parameters and services ----------------------------------------------------------------
    def _on_set(self, params) -> SetParametersResult:
        changes = []
        for p in params:
            spec = self.params.get(p.name)
            if spec is None:
                continue   # parameters of rclpy itself (use_sim_time, ...)
            if spec.read_only:
                return SetParametersResult(successful=False, reason=f"{p.name}: set at start-up only (read-only)")
            reason = spec.check(p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            changes.append((p.name, p.value))
        with self._lock:
            self._pending += changes
        self._wake.set()
        return SetParametersResult(successful=True)

    def _on_reset(self, request, response):
        with self._lock:
            self._reset_requested = True
        self._wake.set()
        response.success = True
        response.message = "back to the static equilibrium at the next block"
        return response

    def _on_pause(self, request, response):
        self.paused = bool(request.data)
        self._wake.set()
        response.success = True
        response.message = "paused" if self.paused else "running"
        self.get_logger().info(response.message)
        return response

    def _apply_pending(self) -> None:
        with self._lock:
            changes, self._pending = self._pending, []
            reset, self._reset_requested = self._reset_requested, False
        done = []
        ramp = None
        speed = None
        for name, value in changes:
            if name == "support":
                self.sim.set_support(value)
            elif name == "clearance_um":
                self.sim.set_clearance(value * 1e-6)
            elif name == "unbalance_g_mm":
                self.sim.set_unbalance(value * 1e-6)
            elif name == "gravity":
                self.sim.set_gravity(9.80665 if value else 0.0)
            elif name == "speed_rpm":
                speed = value
            elif name == "speed_ramp_rpm_s":
                ramp = value
            elif name == "speed_factor":
                self.speed_factor = float(value)
                self._pace_ref = None
            done.append(f"{name}={value}")
        if speed is not None or ramp is not None:
            sp = speed if speed is not None else self.get_parameter("speed_rpm").value
            rp = ramp if ramp is not None else self.get_parameter("speed_ramp_rpm_s").value
            self.sim.set_speed(sp, rp)
        if reset:
            self.sim.reset()
            self.error = None
            done.append("reset")
        if done:
            self.last_change = f"t={self.sim.next_sample_time:.4f} s: " + ", ".join(done)
            self.get_logger().info("applied " + self.last_change)

    # --- stepping -------------------------------------------------------------------------------
    def _run(self) -> None:
        self._pace_ref = None
        while not self._stop.is_set():
            try:
                self._step_once()
            except Exception as exc:   # keep serving parameters and reset whatever went wrong
                if self._stop.is_set() or not self.context.ok():
                    return             # shutting down (a signal ended the context): not an error
                self.error = f"internal error: {type(exc).__name__}: {exc}"
                self.get_logger().error(self.error)

    def _step_once(self) -> None:
        """Apply pending changes, then advance and publish one block (or wait while stopped)."""
        try:
            self._apply_pending()
        except (ValueError, SolverDivergence, RuntimeError) as exc:
            self.error = f"change refused by the core: {exc}"
            self.get_logger().error(self.error)
        if self.paused or self.error:
            self._pace_ref = None
            self._wake.wait(0.05)
            self._wake.clear()
            return
        t0 = self.sim.next_sample_time
        try:
            samples = self.sim.advance(self.block)
        except SolverDivergence as exc:
            self.error = str(exc)
            self.get_logger().error(f"stepping stopped: {exc}")
            self.publish_diagnostics()
            return
        ks = self.rig.squirrel_cage.stiffness(self.sim.speed / (2 * math.pi))
        arrays = stream_arrays(self.rig, self.sim.support, samples, ks)
        self._play_out(samples, t0, arrays["sensors"]["positions"])
        if self._stop.is_set():
            return
        for s in STREAMS:
            self.pubs[s].publish(self.writers[s].fill(t0, **arrays[s]))
        self.blocks += 1
        self._history.append((time.monotonic(), self.sim.next_sample_time))

    def _wall_target(self, t_sim: float) -> float | None:
        if self.speed_factor <= 0.0:
            return None
        if self._pace_ref is None:
            self._pace_ref = (time.monotonic(), t_sim)
        w0, s0 = self._pace_ref
        return w0 + (t_sim - s0) / self.speed_factor

    def _play_out(self, samples, t0: float, sensors) -> None:
        """Monitor samples and /clock over the block's wall time, paced by the speed factor."""
        start = self._wall_target(t0)
        if start is not None:
            late = time.monotonic() - start
            if late > self.block / self.rate / self.speed_factor:
                self.overruns += 1           # a block started more than a block late: behind schedule
                self.get_logger().warning(f"overrun at t = {t0:.3f} s: the block started {late * 1e3:.0f} ms "
                                          f"late", throttle_duration_sec=1.0)
            if late > 1.0:
                self._pace_ref = None        # give up the debt rather than race for seconds
        names = self.layout["sensors"]
        for i in range(0, len(samples), self.monitor_every):
            t = samples.t[i]
            target = self._wall_target(t)
            if target is not None:
                wait = target - time.monotonic()
                if wait > 0 and self._stop.wait(wait):
                    return
            self.clock_pub.publish(Clock(clock=time_msg(t)))
            self.monitor_pub.publish(joint_state(names, t, sensors[i]))
        end = self._wall_target(t0 + len(samples) / self.rate)
        if end is not None:
            wait = end - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)

    def achieved_speed_factor(self) -> float:
        """Simulated seconds per wall second over the last blocks (nan before two blocks)."""
        if len(self._history) < 2:
            return float("nan")
        (w0, s0), (w1, s1) = self._history[0], self._history[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else float("nan")

    def publish_diagnostics(self) -> None:
        sim = self.sim
        steps = max(sim.stats[3], 1.0)
        level, message = OK, "running"
        if self.error:
            level, message = ERROR, self.error
        elif self.paused:
            message = "paused"
        elif self.overruns:
            level, message = WARN, f"{self.overruns} overruns: the solver fell behind the requested speed factor"
        values = {
            "sim_time_s": sim.next_sample_time, "speed_rpm": sim.speed * 30 / math.pi,
            "target_speed_rpm": sim.target_speed * 30 / math.pi, "support": sim.support.value,
            "clearance_um": sim.rig.bearing.clearance * 1e6, "unbalance_g_mm": sim.rig.disk.unbalance * 1e6,
            "gravity_m_s2": sim.rig.gravity, "speed_factor_requested": self.speed_factor,
            "speed_factor_achieved": self.achieved_speed_factor(), "overruns": self.overruns,
            "newton_iterations_per_step": float(sim.stats[0] / steps), "newton_iterations_max": int(sim.stats[1]),
            "max_ball_deformation_um": float(sim.stats[2] * 1e6), "blocks_published": self.blocks,
            "paused": self.paused, "model": "reduced" if sim.reduced else "full", "last_change": self.last_change,
        }
        msg = DiagnosticArray()
        msg.header.stamp = time_msg(sim.next_sample_time)
        msg.status = [status("rotor_twin/simulator: solver", level, message, values)]
        for p in self.diag_pubs:
            p.publish(msg)

    def stop(self) -> None:
        """Stop the stepping thread (call before destroying the node)."""
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=10)


def main(args=None) -> None:
    """Run the simulator node until Ctrl-C or shutdown (console script ``simulator``)."""
    run_node(SimulatorNode, "simulator", (RigConfigError, ValueError), close=lambda node: node.stop(), args=args)


if __name__ == "__main__":
    main()
