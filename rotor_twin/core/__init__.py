"""Physics core of rotor_twin: rig description, FE model, forces, Newmark solver, linear analysis.

numpy, scipy and numba only; never imports rclpy or message packages (a test checks it).
"""
