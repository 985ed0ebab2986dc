"""rotor_twin: a ROS 2 digital twin of the combined-support rotor-bearing rig of Li et al. 2025."""
__version__ = "0.1.0"
