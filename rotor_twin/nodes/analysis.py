"""Analysis node: running spectra, order amplitudes and indicators of the virtual-sensor stream.

Subscribes to sensor blocks (trajectory_msgs/JointTrajectory, ``input_topic``, default
``/rotor_twin/simulator/sensors``) and publishes, for the selected displacement channels:

- ``~/spectrum`` (std_msgs/Float64MultiArray, channel x bin): one amplitude spectrum per completed
  frame of the running spectrum, bin k at ``k * sample_rate_hz / spectrum_length`` Hz;
- ``~/orders`` (std_msgs/Float64MultiArray, channel x quantity): amplitudes and phases of orders
  0.5, 1..5 over the analysis window, at ``update_rate_hz``;
- ``~/indicators`` and ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): one status per channel
  and one for the input stream, at ``update_rate_hz``.

msg_docs/analysis_spectrum.md, analysis_orders.md and analysis_indicators.md give the layouts.

The subscription callback only converts and buffers a block (and completes spectrum frames, one
FFT per hop); the indicators are computed in the timer from a copy of the buffered window.
Discontinuities of the input (gaps, overlaps, time going back, a changed channel layout) reset
the running spectrum and the window, so no spectrum or indicator mixes two segments.
Algorithms live in rotor_twin.analysis; :func:`rotor_twin.analysis.window.window_indicators` composes them.
"""
from __future__ import annotations

import itertools
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, fields

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from ..analysis.indicators import ERROR, OK, WARN, SeverityZones, level_from_thresholds, severity
from ..analysis.spectra import RunningSpectrum
from ..analysis.window import (KEYPHASOR_ANGLE, KEYPHASOR_SPEED, ORDERS, WindowIndicators, select_rows,
                               window_indicators, xy_pairs)
from .convert import BlockError, matrix_msg, msg_to_block, status
from .lifecycle import run_node

#: Column labels of ``~/orders`` (dim1 'quantity'): amplitudes in m, then phases in rad.
ORDER_QUANTITIES = tuple(f"A{k:g}" for k in ORDERS) + tuple(f"phase{k:g}" for k in ORDERS)
STALE = 3                   # diagnostic_msgs/DiagnosticStatus.STALE (OK, WARN, ERROR from indicators)
STATUS_PREFIX = "rotor_twin/analysis: "
INPUT_STATUS = STATUS_PREFIX + "input"
DEFAULT_INPUT = "/rotor_twin/simulator/sensors"
_TWO_PI = 2.0 * math.pi


def default_channels() -> list[str]:
    """Probe channels of the default rig, x then y per probe (probe1_x, probe1_y, ...)."""
    from ..core.rig import default_rig_path, load_rig

    return [f"{p.name}_{a}" for p in load_rig(default_rig_path()).probes for a in "xy"]


# --- parameters ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class AnalysisConfig:
    """The node's parameters, validated (field names are the parameter names)."""

    input_topic: str
    channels: tuple[str, ...]
    keyphasor_angle_channel: str
    keyphasor_speed_channel: str
    sample_rate_hz: float
    spectrum_length: int
    spectrum_overlap: float
    window: str
    analysis_length: int
    update_rate_hz: float
    min_speed_rpm: float
    harmonic_ratio_warn: float
    harmonic_ratio_error: float
    displacement_pp_warn_um: float
    displacement_pp_error_um: float
    velocity_rms_zones_mm_s: tuple[float, ...]

    @property
    def spectrum_resolution_hz(self) -> float:
        """Bin spacing of ``~/spectrum`` in Hz."""
        return self.sample_rate_hz / self.spectrum_length

    def check(self) -> None:
        """Raise ValueError whose message starts with the parameter at fault and says what is allowed."""
        ch = self.channels
        if not ch:
            raise ValueError("channels: empty; expected at least one displacement channel of the input "
                             "stream, e.g. ['probe1_x', 'probe1_y']")
        if any(not c for c in ch) or len(set(ch)) != len(ch):
            raise ValueError(f"channels: {list(ch)!r} has empty or repeated names; expected distinct "
                             f"channel names")
        kp = (self.keyphasor_angle_channel, self.keyphasor_speed_channel)
        for name, value in zip(("keyphasor_angle_channel", "keyphasor_speed_channel"), kp):
            if not value:
                raise ValueError(f"{name}: empty; expected the name of a channel of the input stream")
        if kp[0] == kp[1]:
            raise ValueError(f"keyphasor_speed_channel: {kp[1]!r} is also keyphasor_angle_channel; "
                             f"expected the speed (rad/s) and the angle (rad) channels")
        for c in ch:
            if c in kp:
                raise ValueError(f"channels: {c!r} is a keyphasor channel; expected displacement "
                                 f"channels (m) such as probe1_x")
            if c.startswith("accel"):
                raise ValueError(f"channels: {c!r} is an accelerometer (m/s^2); the indicators take "
                                 f"displacement channels (m) such as probe1_x")
        try:
            RunningSpectrum(self.spectrum_length, self.spectrum_overlap, self.window, self.sample_rate_hz)
        except ValueError as err:
            text = str(err)
            for core, param in (("length:", "spectrum_length:"), ("overlap:", "spectrum_overlap:"),
                                ("fs:", "sample_rate_hz:")):
                if text.startswith(core):
                    text = param + text[len(core):]
            if text.startswith("window:"):
                text = (f"window: {self.window!r} is not a window scipy.signal.get_window knows by name "
                        f"alone; expected e.g. hann, hamming, blackman, blackmanharris, flattop, boxcar")
            raise ValueError(text) from None
        for what, unit in (("harmonic_ratio", ""), ("displacement_pp", "_um")):
            warn, error = getattr(self, f"{what}_warn{unit}"), getattr(self, f"{what}_error{unit}")
            if not warn <= error:
                raise ValueError(f"{what}_warn{unit}: {warn:g} is above {what}_error{unit} = {error:g}; "
                                 f"expected warn <= error")
        z = self.velocity_rms_zones_mm_s
        if len(z) != 3 or not all(math.isfinite(v) and v > 0 for v in z) or not z[0] < z[1] < z[2]:
            raise ValueError(f"velocity_rms_zones_mm_s: {list(z)!r}; expected three increasing limits "
                             f"> 0 in mm/s RMS (zone boundaries A/B, B/C, C/D), e.g. [2.8, 7.1, 18.0]")


@dataclass(frozen=True)
class _Param:
    name: str
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    constraints: str = ""


_PARAMS = (
    _Param("input_topic", "topic of the sensor blocks (trajectory_msgs/JointTrajectory; start-up only: "
           "set with -p input_topic:=... or remap the default name)", read_only=True),
    _Param("channels", "displacement channels (m) to analyse, in the order of the rows of ~/spectrum "
           "and ~/orders; x/y pairs (<name>_x, <name>_y) also get orbit indicators",
           constraints="distinct names; not the keyphasor channels, not accelerometers"),
    _Param("keyphasor_angle_channel", "channel with the unwrapped shaft angle in rad"),
    _Param("keyphasor_speed_channel", "channel with the shaft speed in rad/s"),
    _Param("sample_rate_hz", "sample rate of the input in Hz; blocks at another rate are dropped and "
           "reported", 1.0, 1.0e6),
    _Param("spectrum_length", "frame length of ~/spectrum in samples: bin k of spectrum_length/2 + 1 is "
           "at k * sample_rate_hz / spectrum_length Hz (1 Hz bins at 2048 and 2048 Hz)", 16, 1 << 20),
    _Param("spectrum_overlap", "fraction of a spectrum frame shared with the next (hop = length - "
           "round(overlap * length) samples)", 0.0, 0.95),
    _Param("window", "spectrum window, a scipy.signal.get_window name without parameter",
           constraints="e.g. hann, hamming, blackman, blackmanharris, flattop, boxcar"),
    _Param("analysis_length", "samples of the analysis window of ~/orders and the indicators (8192 = 4 s "
           "at 2048 Hz: 160 revolutions at 2400 rpm for the Poincare section); indicators are "
           "published once the window is full", 256, 1 << 22),
    _Param("update_rate_hz", "how often in Hz the node looks for new samples; indicators and orders are "
           "computed and published once per new block (and repeated once a second without new data), so "
           "the latency from block arrival to indicators is below 1/update_rate_hz plus the computation",
           0.1, 100.0),
    _Param("min_speed_rpm", "below this mean shaft speed in rpm the order indicators are not computed", 0.0,
           1.0e6),
    _Param("harmonic_ratio_warn", "harmonic ratio sqrt(A2^2 + .. + A5^2) / A1 (dimensionless) from "
           "which a channel is WARN", 0.0, 1.0e6),
    _Param("harmonic_ratio_error", "harmonic ratio (dimensionless) from which a channel is ERROR", 0.0,
           1.0e6),
    _Param("displacement_pp_warn_um", "peak-to-peak displacement of a channel in um from which it is WARN "
           "(example limit, set per machine)", 0.0, 1.0e6),
    _Param("displacement_pp_error_um", "peak-to-peak displacement in um from which a channel is ERROR",
           0.0, 1.0e6),
    _Param("velocity_rms_zones_mm_s", "zone boundaries A/B, B/C, C/D of the 10-1000 Hz RMS velocity in "
           "mm/s (ISO 20816-style example limits); zone C is WARN, D is ERROR",
           constraints="three increasing values > 0"),
)

_DEFAULTS = dict(
    input_topic=DEFAULT_INPUT, keyphasor_angle_channel=KEYPHASOR_ANGLE,
    keyphasor_speed_channel=KEYPHASOR_SPEED, sample_rate_hz=2048.0, spectrum_length=2048,
    spectrum_overlap=0.5, window="hann", analysis_length=8192, update_rate_hz=50.0, min_speed_rpm=60.0,
    harmonic_ratio_warn=0.25, harmonic_ratio_error=0.5, displacement_pp_warn_um=150.0,
    displacement_pp_error_um=300.0, velocity_rms_zones_mm_s=[2.8, 7.1, 18.0],
)

# parameters whose change restarts the running spectrum and the analysis window
_RESTART = ("channels", "keyphasor_angle_channel", "keyphasor_speed_channel", "sample_rate_hz",
            "spectrum_length", "spectrum_overlap", "window", "analysis_length")


def _descriptor(p: _Param, default) -> ParameterDescriptor:
    d = ParameterDescriptor(name=p.name, description=p.description, read_only=p.read_only,
                            additional_constraints=p.constraints)
    if isinstance(default, int):
        d.type = ParameterType.PARAMETER_INTEGER
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
    elif isinstance(default, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        d.floating_point_range = [FloatingPointRange(from_value=float(p.low), to_value=float(p.high),
                                                     step=0.0)]
    elif isinstance(default, str):
        d.type = ParameterType.PARAMETER_STRING
    elif all(isinstance(v, str) for v in default):
        d.type = ParameterType.PARAMETER_STRING_ARRAY
    else:
        d.type = ParameterType.PARAMETER_DOUBLE_ARRAY
    return d


def config_from_values(values: dict) -> AnalysisConfig:
    """Validated AnalysisConfig of parameter values (ValueError naming the parameter at fault)."""
    v = dict(values)
    v["channels"] = tuple(v["channels"])
    v["velocity_rms_zones_mm_s"] = tuple(float(a) for a in v["velocity_rms_zones_mm_s"])
    cfg = AnalysisConfig(**{f.name: v[f.name] for f in fields(AnalysisConfig)})
    cfg.check()
    return cfg


# --- indicators of one window (no ROS) ----------------------------------------------------------

def grade(ind: WindowIndicators, i: int, cfg: AnalysisConfig) -> tuple[int, str, str]:
    """Level, message and severity zone of channel i from the configured thresholds."""
    reasons, level = [], OK
    if ind.orders_valid:
        hr = float(ind.harmonic_ratio[i])
        lv = level_from_thresholds(hr, cfg.harmonic_ratio_warn, cfg.harmonic_ratio_error)
        if lv > OK:
            limit = cfg.harmonic_ratio_warn if lv == WARN else cfg.harmonic_ratio_error
            reasons.append(f"harmonic ratio {hr:.3g} >= {limit:g}")
        level = max(level, lv)
    pp_um = float(ind.displacement_pp_m[i]) * 1e6
    lv = level_from_thresholds(pp_um, cfg.displacement_pp_warn_um, cfg.displacement_pp_error_um)
    if lv > OK:
        limit = cfg.displacement_pp_warn_um if lv == WARN else cfg.displacement_pp_error_um
        reasons.append(f"displacement {pp_um:.4g} um p-p >= {limit:g} um")
    level = max(level, lv)
    zones = SeverityZones(velocity_rms_m_s=tuple(v * 1e-3 for v in cfg.velocity_rms_zones_mm_s))
    sev = severity(float(ind.displacement_pp_m[i]), float(ind.velocity_rms_m_s[i]), zones)
    if sev.level > OK:
        reasons.append(f"velocity {sev.velocity_rms_m_s * 1e3:.3g} mm/s RMS: zone {sev.zone}")
    level = max(level, sev.level)
    if not ind.orders_valid:
        reasons.append(f"speed {ind.speed_rad_s * 60 / _TWO_PI:.4g} rpm below min_speed_rpm "
                       f"{cfg.min_speed_rpm:g}: no order indicators")
    return level, "; ".join(reasons) or "OK", sev.zone


# --- the node -----------------------------------------------------------------------------------

class _SampleWindow:
    """The last `capacity` samples of a fixed set of rows, kept as the received blocks."""

    _versions = itertools.count()   # shared: a version never repeats, even across windows

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.clear()

    def clear(self) -> None:
        self._blocks: deque = deque()
        self._total = 0
        self.t_end = math.nan       # time of the last sample in s
        self.arrival = math.nan     # time.monotonic() of the newest block
        self.version = next(self._versions)     # changes with every append or clear

    @property
    def n(self) -> int:
        return min(self._total, self.capacity)

    def append(self, rows: np.ndarray, t_end: float, arrival: float) -> None:
        self._blocks.append(rows)
        self._total += rows.shape[1]
        while self._total - self._blocks[0].shape[1] >= self.capacity:
            self._total -= self._blocks.popleft().shape[1]
        self.t_end, self.arrival = t_end, arrival
        self.version = next(self._versions)

    def data(self) -> np.ndarray:
        return np.concatenate(list(self._blocks), axis=1)[:, -self.capacity:]


_COUNTERS = ("blocks", "samples", "gaps", "missing_samples", "overlaps", "out_of_order",
             "channel_layout_changes", "malformed", "missing_channels", "resets")


class AnalysisNode(Node):
    """Spectra, orders and indicators of the sensor stream (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("analysis", namespace="/rotor_twin", **kwargs)
        defaults = dict(_DEFAULTS, channels=default_channels())
        for p in _PARAMS:
            self.declare_parameter(p.name, defaults[p.name], _descriptor(p, defaults[p.name]))
        self._cfg = config_from_values(self._parameter_values())   # bad start-up values: ValueError
        self._lock = threading.Lock()
        self._counts = dict.fromkeys(_COUNTERS, 0)
        self._last_log: dict[str, float] = {}
        self._event = ""            # the last discontinuity or dropped block, for the input status
        self._warn = False          # WARN the input until the window refills after an event
        self._names: tuple[str, ...] | None = None      # layout of the last well-formed block
        self._next_t: float | None = None               # expected time of the next sample, s
        self._prev_first = math.nan                     # first sample time of the last accepted block
        self._cache: tuple | None = None                # (window version, statuses, orders msg)
        self._restart()

        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._after_set)
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50)
        self.create_subscription(JointTrajectory, self._cfg.input_topic, self._on_block, qos)
        self._spectrum_pub = self.create_publisher(Float64MultiArray, "~/spectrum", 10)
        self._orders_pub = self.create_publisher(Float64MultiArray, "~/orders", 10)
        self._indicators_pub = self.create_publisher(DiagnosticArray, "~/indicators", 10)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._last_publish = -math.inf
        self._timer = self.create_timer(1.0 / self._cfg.update_rate_hz, self._on_timer)
        self.get_logger().info(
            f"analysing {list(self._cfg.channels)} of {self._cfg.input_topic}: spectrum bins "
            f"{self._cfg.spectrum_resolution_hz:g} Hz, window {self._cfg.analysis_length} samples")

    @property
    def config(self) -> AnalysisConfig:
        return self._cfg

    # parameters

    def _parameter_values(self, changes=()) -> dict:
        values = {p.name: self.get_parameter(p.name).value for p in _PARAMS}
        values.update({p.name: p.value for p in changes})
        return values

    def _on_set(self, params) -> SetParametersResult:
        try:
            config_from_values(self._parameter_values(params))
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _after_set(self, params) -> None:
        cfg = config_from_values(self._parameter_values())
        with self._lock:
            old, self._cfg = self._cfg, cfg
            if any(getattr(old, n) != getattr(cfg, n) for n in _RESTART):
                self._restart()
                self._next_t = None     # a new segment: the next block is not checked against the last
            self._cache = None
        if cfg.update_rate_hz != old.update_rate_hz:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / cfg.update_rate_hz, self._on_timer)
        self.get_logger().info("parameters set: " + ", ".join(f"{p.name}={p.value!r}" for p in params))

    def _restart(self) -> None:
        cfg = self._cfg
        self._spectrum = RunningSpectrum(cfg.spectrum_length, cfg.spectrum_overlap, cfg.window,
                                         cfg.sample_rate_hz)
        self._window = _SampleWindow(cfg.analysis_length)

    # input

    def _report(self, kind: str, text: str) -> None:
        """Count an input event, keep it for the input status, log it (at most once a second per kind)."""
        self._counts[kind] += 1
        self._event = text
        self._warn = True
        now = time.monotonic()
        if now - self._last_log.get(kind, -math.inf) >= 1.0:
            self._last_log[kind] = now
            self.get_logger().warning(f"{text} ({kind}: {self._counts[kind]} so far)")

    def _reset(self) -> None:
        self._counts["resets"] += 1
        self._spectrum.reset()
        self._window.clear()

    def _select(self, block) -> np.ndarray:
        """Rows (channels..., angle, speed) of a well-formed block; BlockError if it cannot be used."""
        cfg = self._cfg
        if "positions" not in block.fields:
            raise BlockError(f"no positions (fills {tuple(block.fields) or 'nothing'})")
        if block.n >= 2:
            rate = block.rate_hz()
            span = (block.n - 1) / cfg.sample_rate_hz
            # offsets are whole nanoseconds: allow their rounding on top of 1 ppm
            if rate is None or abs(block.offsets[-1] - block.offsets[0] - span) > 1e-9 + 1e-6 * span:
                got = "uneven time_from_start" if rate is None else f"{rate:.9g} Hz"
                raise BlockError(f"sample rate {got}; parameter sample_rate_hz is {cfg.sample_rate_hz:g} Hz")
        wanted = cfg.channels + (cfg.keyphasor_angle_channel, cfg.keyphasor_speed_channel)
        try:
            return select_rows(block.fields["positions"], block.names, wanted)
        except ValueError as err:
            raise BlockError(str(err)) from None

    def _on_block(self, msg: JointTrajectory) -> None:
        arrival = time.monotonic()
        frames = []
        with self._lock:
            cfg = self._cfg
            self._counts["blocks"] += 1
            try:
                block = msg_to_block(msg)
            except BlockError as err:
                self._report("malformed", f"dropped a malformed block (stamp {msg.header.stamp.sec}."
                             f"{msg.header.stamp.nanosec:09d} s): {err}")
                return
            names = tuple(block.names)
            if self._names is not None and names != self._names:
                self._report("channel_layout_changes", f"channel layout changed at t = {block.t0:.6f} s: "
                             f"{list(names)} after {list(self._names)}; spectrum and window reset")
                self._reset()
                self._next_t = None
            self._names = names
            missing = [c for c in cfg.channels + (cfg.keyphasor_angle_channel, cfg.keyphasor_speed_channel)
                       if c not in names]
            if missing:
                self._report("missing_channels", f"dropped the block at t = {block.t0:.6f} s: it lacks "
                             f"{missing} (parameters channels / keyphasor_*_channel); it has {list(names)}")
                return
            try:
                rows = self._select(block)
            except BlockError as err:
                self._report("malformed", f"dropped the block at t = {block.t0:.6f} s: {err}")
                return
            t_first = block.t0 + block.offsets[0]
            self._check_continuity(t_first)
            self._prev_first = t_first
            self._counts["samples"] += block.n
            self._next_t = t_first + block.n / cfg.sample_rate_hz
            self._window.append(rows, self._next_t - 1.0 / cfg.sample_rate_hz, arrival)
            frames = self._spectrum.push(rows[:len(cfg.channels)])
        for _, amp in frames:
            self._spectrum_pub.publish(matrix_msg(amp, ("channel", "bin")))

    def _check_continuity(self, t_first: float) -> None:
        """Reset the spectrum and the window if a block does not start where the last one ended."""
        if self._next_t is None:
            return
        fs = self._cfg.sample_rate_hz
        d = t_first - self._next_t
        if abs(d) <= 0.5 / fs:
            return
        if d > 0:
            self._report("gaps", f"gap: {round(d * fs)} samples missing before t = {t_first:.6f} s; "
                         f"spectrum and window reset")
            self._counts["missing_samples"] += round(d * fs)
        elif t_first >= self._prev_first - 0.5 / fs:
            self._report("overlaps", f"overlap: the block at t = {t_first:.6f} s repeats "
                         f"{round(-d * fs)} samples (expected t = {self._next_t:.6f} s); spectrum and "
                         f"window reset")
        else:
            self._report("out_of_order", f"time went back: the block at t = {t_first:.6f} s starts "
                         f"before the previous one ({self._prev_first:.6f} s); spectrum and window reset")
        self._reset()

    # output

    def _on_timer(self) -> None:
        with self._lock:
            cfg, win = self._cfg, self._window
            counts, event, warn_pending = dict(self._counts), self._event, self._warn
            full = win.n >= win.capacity
            if full:
                self._warn = False
            cached = self._cache if self._cache and self._cache[0] == win.version else None
            data = win.data() if full and cached is None else None
            version, n, arrival, t_end = win.version, win.n, win.arrival, win.t_end
        statuses, orders = [], None
        now = time.monotonic()
        if cached is not None and full and now - self._last_publish < 1.0:
            return            # nothing new: republish the last indicators once a second only
        self._last_publish = now
        if cached is not None:
            _, statuses, orders = cached
        elif data is not None:
            try:
                statuses, orders = self._indicators(cfg, data, t_end)
            except (ValueError, np.linalg.LinAlgError) as err:    # keep serving the input status
                self.get_logger().error(f"indicators failed: {err}", throttle_duration_sec=10.0)
                statuses = [status(STATUS_PREFIX + c, ERROR, f"indicators failed: {err}", {})
                            for c in cfg.channels]
            with self._lock:
                self._cache = (version, statuses, orders)
        latency_ms = f"{(time.monotonic() - arrival) * 1e3:.6g}" if full else "nan"
        out = DiagnosticArray()
        out.header.stamp = self.get_clock().now().to_msg()
        for s in statuses:
            for kv in s.values:
                if kv.key == "latency_ms":
                    kv.value = latency_ms
        if not full:
            fill = (f"filling the analysis window: {n} of {cfg.analysis_length} samples "
                    f"({n / cfg.sample_rate_hz:.3g} of {cfg.analysis_length / cfg.sample_rate_hz:.3g} s)")
            statuses = [status(STATUS_PREFIX + c, STALE, fill, {"samples": n}) for c in cfg.channels]
        out.status = list(statuses) + [self._input_status(cfg, counts, event, warn_pending, arrival)]
        if orders is not None:
            self._orders_pub.publish(orders)
        self._indicators_pub.publish(out)
        self._diagnostics_pub.publish(out)

    def _indicators(self, cfg: AnalysisConfig, data: np.ndarray, t_end: float):
        """Channel statuses and the orders message of a full window (the heavy part of a tick)."""
        c = len(cfg.channels)
        ind = window_indicators(data[:c], data[c], data[c + 1], cfg.sample_rate_hz, cfg.channels,
                                min_speed_rad_s=cfg.min_speed_rpm * _TWO_PI / 60.0)
        pairs = xy_pairs(cfg.channels)
        statuses = []
        for i, name in enumerate(cfg.channels):
            level, message, zone = grade(ind, i, cfg)
            values = {
                "amplitude_1x_um": float(ind.amplitude[i, 1]) * 1e6,
                "amplitude_2x_um": float(ind.amplitude[i, 2]) * 1e6,
                "amplitude_0.5x_um": float(ind.amplitude[i, 0]) * 1e6,
                "phase_1x_deg": math.degrees(float(ind.phase[i, 1])),
                "harmonic_ratio": float(ind.harmonic_ratio[i]),
                "subharmonic_ratio": float(ind.subharmonic_ratio[i]),
                "nonsynchronous_fraction": float(ind.nonsynchronous_fraction[i]),
                "displacement_pp_um": float(ind.displacement_pp_m[i]) * 1e6,
            }
            if i in pairs:
                values["orbit_pp_um"] = float(ind.orbit_pp_m[i]) * 1e6
            values.update({
                "period_class": ind.period_class[i],
                "chaos_k": float(ind.chaos_k[i]),
                "poincare_dispersion": float(ind.poincare_dispersion[i]),
                "velocity_rms_mm_s": float(ind.velocity_rms_m_s[i]) * 1e3,
                "severity_zone": zone,
                "speed_rpm": ind.speed_rad_s * 60.0 / _TWO_PI,
                "window_s": data.shape[1] / cfg.sample_rate_hz,
                "window_end_s": float(t_end),
                "latency_ms": math.nan,           # filled in at each publication
            })
            statuses.append(status(STATUS_PREFIX + name, level, message, values))
        orders = None
        if ind.orders_valid:
            orders = matrix_msg(np.hstack([ind.amplitude, ind.phase]), ("channel", "quantity"))
        return statuses, orders

    def _input_status(self, cfg, counts, event, warn_pending, arrival) -> DiagnosticStatus:
        values = dict(counts)
        values.update({
            "topic": self.resolve_topic_name(cfg.input_topic),
            "sample_rate_hz": cfg.sample_rate_hz,
            "spectrum_resolution_hz": cfg.spectrum_resolution_hz,
            "spectrum_bins": cfg.spectrum_length // 2 + 1,
            "analysis_window_s": cfg.analysis_length / cfg.sample_rate_hz,
            "last_block_age_s": time.monotonic() - arrival if math.isfinite(arrival) else math.nan,
            "last_event": event or "none",
        })
        if counts["blocks"] == 0:
            level, message = STALE, f"no block received on {values['topic']}"
        elif warn_pending:
            level, message = WARN, event
        else:
            level, message = OK, "receiving blocks"
        return status(INPUT_STATUS, level, message, values)


def main(args=None) -> None:
    """Run the analysis node until Ctrl-C or shutdown (console script ``analysis``)."""
    run_node(AnalysisNode, "analysis", (ValueError, InvalidParameterValueException), args=args)


if __name__ == "__main__":
    main()
