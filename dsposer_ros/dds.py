"""The DDS environment of every process the project starts (demo, tests, benchmarks).

By default every participant stays on 127.0.0.1 through config/fastdds_loopback.xml. Set
DSPOSER_DDS_PROFILE=system to leave the middleware as the user configured it, or to the path of
another Fast DDS XML profile.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

from dsposer_ros.errors import DsposerError
from dsposer_ros.resources import find_resource

PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def loopback_profile() -> str:
    return str(find_resource("config/fastdds_loopback.xml"))


def apply_dds_environment(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """Point Fast DDS at the project's profile (unless DSPOSER_DDS_PROFILE=system); returns env."""
    env = os.environ if env is None else env
    choice = env.get("DSPOSER_DDS_PROFILE", "loopback")
    if choice == "system":
        return env
    profile = loopback_profile() if choice == "loopback" else choice
    if not os.path.isfile(profile):
        raise DsposerError(f"DSPOSER_DDS_PROFILE={choice}: no such profile file {profile}")
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    for name in PROFILE_VARIABLES:
        env[name] = profile
    # With the profile, LOCALHOST would make rmw_fastrtps add unrestricted transports.
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    env.pop("ROS_STATIC_PEERS", None)
    return env
