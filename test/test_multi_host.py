"""The graph split across two hosts: two network namespaces joined by a veth pair that the test
makes (nothing else is reachable), each side with a profile from `dsposer dds-profile`.

Host A (the headset's) publishes head poses and its device hand tracking and runs hand detection
(device mode) and the imputation node;
host B (a server) runs the body generator (the diffusion model, as live) on what comes over the
link and receives its bodies. Both on ROS_DOMAIN_ID 7, as the README's recipe.
Once with unicast discovery between the two peers, once through a Fast DDS discovery server on
host B (networks without multicast).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from helpers.netns import netns_refusal, two_hosts

from dsposer_ros.dds_profiles import client_profile, peers_profile, server_profile

REFUSAL = netns_refusal()
pytestmark = pytest.mark.skipif(REFUSAL is not None, reason=REFUSAL or "")

HEADSET = textwrap.dedent(
    """
    import time, numpy as np, rclpy
    from geometry_msgs.msg import PoseStamped
    from dsposer_msgs.msg import BodyPose, HandObservations, HandObservation, ImputedHandTrajectory
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from dsposer_ros.ros.conversions import hand_observation, numpy_to_pose, to_stamp
    rclpy.init()
    node = rclpy.create_node("headset_probe")
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    heads = node.create_publisher(PoseStamped, "/hmd/pose", qos)
    hands = node.create_publisher(HandObservations, "/hands/device", qos)
    # A discovery server tells a client only of the endpoints that match its own: a silent
    # writer of windows and a reader of bodies let this probe see the route to host B (else it
    # waited its whole deadline, 40 s, with the server profiles)
    node.create_publisher(ImputedHandTrajectory, "/hands/imputed", qos)
    node.create_subscription(BodyPose, "/body/pose", lambda m: None, qos)
    deadline = time.monotonic() + 40
    # head poses go to both hosts: hand detection and the imputation here, the body generator
    # there; and the windows' way to host B (the generator and the server listen) is known here
    while time.monotonic() < deadline and not (
        heads.get_subscription_count() >= 3 and hands.get_subscription_count()
        and node.count_subscribers("/hands/imputed") >= 2
        and node.count_publishers("/body/pose") >= 1):
        rclpy.spin_once(node, timeout_sec=0.1)
    print("route to host B seen" if time.monotonic() < deadline else "deadline", flush=True)
    time.sleep(2.0)  # and matched by the nodes as well (volatile: none may be lost)
    for i in range(80):
        stamp = to_stamp(1_700_000_000_000_000_000 + i * 33_333_333)
        h = PoseStamped(); h.header.stamp = stamp; h.header.frame_id = "world"
        h.pose = numpy_to_pose(np.array([0.5 + 0.01 * i, 0.0, 1.6]))
        o = HandObservations(); o.header = h.header
        q = np.array([0.0, 0.0, 0.0, 1.0])
        o.left = hand_observation(i % 10 < 3, np.array([0.8, 0.2, 1.1]), q, source=2)
        o.right = hand_observation(i % 7 == 0, np.array([0.8, -0.2, 1.1]), q, source=2)
        heads.publish(h); hands.publish(o)
        rclpy.spin_once(node, timeout_sec=0.01)
        time.sleep(0.02)  # about the headset's 30 Hz: hand detection reads best effort
    heads.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    hands.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    time.sleep(3)
    """
)
SERVER = textwrap.dedent(
    """
    import sys, time, rclpy
    from dsposer_msgs.msg import BodyPose, ImputedHandTrajectory
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node("server_probe")
    windows, bodies = [], []
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(ImputedHandTrajectory, "/hands/imputed", windows.append, qos)
    node.create_subscription(BodyPose, "/body/pose", bodies.append, qos)
    deadline = time.monotonic() + 80
    # both: bodies of the first windows can be in before the last window (a reader matched
    # late misses the first window, so the third to come is the fourth of four)
    while time.monotonic() < deadline and (len(bodies) < 60 or len(windows) < 3):
        rclpy.spin_once(node, timeout_sec=0.1)
    print("windows", len(windows), [len(m.stamps) for m in windows], "bodies", len(bodies),
          flush=True)
    sys.exit(0 if len(windows) >= 3 and len(bodies) >= 60 else 1)
    """
)


def _env(profile: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["DSPOSER_DDS_PROFILE"] = str(profile)
    env["ROS_DOMAIN_ID"] = "7"  # not the default 0: the README's two-host recipe sets one
    from dsposer_ros.dds import apply_dds_environment

    return dict(apply_dds_environment(env))


@pytest.mark.parametrize("discovery", ["peers", "server"])
def test_bodies_come_from_the_other_host(tmp_path: Path, discovery: str) -> None:
    (tmp_path / "headset.py").write_text(HEADSET)
    (tmp_path / "server.py").write_text(SERVER)
    with two_hosts() as hosts:
        a, b = hosts.addresses
        if discovery == "peers":
            profiles = (peers_profile(a, [b]), peers_profile(b, [a]), peers_profile(b, [a]))
        else:
            profiles = (client_profile(a, b), server_profile(b), client_profile(b, b))
        paths = []
        for name, text in zip(("a.xml", "b.xml", "b_client.xml"), profiles, strict=True):
            paths.append(tmp_path / name)
            paths[-1].write_text(text)
        env_a, env_b, env_b_client = (_env(p) for p in paths)
        python = sys.executable
        # host B first: with a discovery server, it is the server
        server = subprocess.Popen(hosts.command(1, [python, str(tmp_path / "server.py")]),
                                  env=env_b, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True)  # fmt: skip
        # each host starts its share of the graph, as the README's recipe
        up = [python, "-m", "dsposer_ros.cli", "up"]
        headset_side = subprocess.Popen(
            hosts.command(0, [*up, "--mode", "device", "--nodes", "hand_detection", "imputation",
                              "--log-dir", str(tmp_path / "logs_a")]),
            env=env_a, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        generator = subprocess.Popen(
            hosts.command(1, [*up, "--nodes", "body_generator",
                              "--log-dir", str(tmp_path / "logs_b")]),
            env=env_b_client, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        headset = subprocess.Popen(hosts.command(0, [python, str(tmp_path / "headset.py")]),
                                   env=env_a, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True)  # fmt: skip
        try:
            out, _ = server.communicate(timeout=90)
        finally:
            for p in (headset, headset_side, generator, server):
                p.terminate()
            logs = {n: p.communicate(timeout=20)[0] for n, p in
                    (("headset side", headset_side), ("generator", generator),
                     ("headset", headset))}  # fmt: skip
    assert server.returncode == 0, (out, logs)
    assert "route to host B seen" in logs["headset"], logs
    # the imputation's windows of 40 samples every 20 are [20, 40, 40, 40] for the 80 poses; the
    # probe stops at its third, or sees only the last three if its reader matched late
    line = next(line for line in out.splitlines() if line.startswith("windows"))
    lengths = line.split("[", 1)[1].split("]", 1)[0]
    assert lengths in ("20, 40, 40", "20, 40, 40, 40", "40, 40, 40"), out
