"""Every test process talks DDS on loopback only, in a domain of its own."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dsposer_ros.dds import apply_dds_environment

# One domain per pytest process, so parallel runs on one machine do not see each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["DSPOSER_DDS_PROFILE"] = os.environ.get("DSPOSER_DDS_PROFILE", "loopback")
apply_dds_environment()

SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"{SHARED} (the project's shared data) is not here")
    return SHARED


@pytest.fixture
def rclpy_context():
    """An initialised rclpy context for in-test nodes, shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)
