"""Node processes and a listening node for the launcher and the end-to-end benchmark."""
from __future__ import annotations

import signal
import subprocess
import sys
import threading


def node_command(module: str, params: dict) -> list[str]:
    """The command line that runs ``module``'s main with ROS parameters ``params``."""
    cmd = [sys.executable, "-m", module, "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    return cmd


def stop_processes(procs, timeout: float = 15.0) -> None:
    """SIGINT to every process still running, wait for all, kill what does not stop in time."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()


class Listener:
    """A node on a private context, spun by an executor thread; ``close()`` shuts it all down.

    rclpy's signal handlers are not installed: the caller owns SIGINT and SIGTERM.
    """

    def __init__(self, name: str, namespace: str = ""):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, namespace=namespace, context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)

    def start(self) -> "Listener":
        self._thread.start()
        return self

    def close(self) -> None:
        self._executor.shutdown()
        self._thread.join(timeout=5)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
