"""Shared fixtures: the default rig, and markers."""
from __future__ import annotations

import pytest

from rotor_twin.core.rig import default_rig_path, load_rig

pytest_plugins = ["ros_env"]     # the ros_env fixture (test/ros_env.py)


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: validation that takes minutes; run with `make test-slow`")


@pytest.fixture(scope="session")
def rig():
    """The default rig of config/rig.yaml."""
    return load_rig(default_rig_path())
