"""Fast DDS profiles for a graph split across hosts (Fast DDS 2.14, ROS 2 Jazzy).

    dsposer dds-profile peers --local 192.168.1.20 --peer 192.168.1.30 > two_hosts.xml
    dsposer dds-profile client --local 192.168.1.20 --server 192.168.1.30 > client.xml
    dsposer dds-profile server --local 192.168.1.30 > server.xml
    DSPOSER_DDS_PROFILE=two_hosts.xml dsposer up ...

Like the loopback profile, each keeps every participant on the one interface named (UDPv4 on
`--local` only, no shared memory, no multicast), so nothing leaves by another network:
    peers   unicast discovery to the listed hosts (initial peers): networks without multicast,
            a handful of hosts
    server  a discovery server on this host (fixed port, default 11811); every other host runs
            `client` profiles pointing at it: networks without multicast, any number of hosts
The Fast DDS on PyPI is built without DDS Security: use a network you trust (or SROS2 on a native
install, see README).
"""

from __future__ import annotations

import argparse
import ipaddress
import sys
from xml.sax.saxutils import escape

from dsposer_ros.errors import DsposerError

SERVER_PORT = 11811
# The discovery server's GUID prefix: any fixed 12 bytes, the same in server and clients.
SERVER_PREFIX = "44.53.50.4f.53.45.52.00.00.00.00.01"


def _ip(text: str) -> str:
    try:
        return str(ipaddress.IPv4Address(text))
    except ValueError as err:
        raise DsposerError(f"{text!r} is not an IPv4 address: {err}") from None


def _locator(address: str, port: int | None = None) -> str:
    port_xml = f"<port>{port}</port>" if port is not None else ""
    return f"<locator><udpv4><address>{escape(address)}</address>{port_xml}</udpv4></locator>"


def _profile(local: str, builtin: str, prefix: str = "") -> str:
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- dsposer_ros: UDPv4 on {local} only (no shared memory, no multicast); made by
     `dsposer dds-profile`. Use with DSPOSER_DDS_PROFILE=<this file>. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dsposer_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>{local}</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="dsposer_network" is_default_profile="true">
      <rtps>{prefix}
        <userTransports><transport_id>dsposer_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>{builtin}
        </builtin>
        <defaultUnicastLocatorList>{_locator(local)}</defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def peers_profile(local: str, peers: list[str]) -> str:
    """Unicast discovery between the listed hosts, announcing every 0.5 s as the loopback
    profile does (a node that restarts hears the others within ~0.5 s instead of up to 3 s;
    docs/architecture.md, "Discovery")."""
    local = _ip(local)
    hosts = [local, *(_ip(p) for p in peers)]
    initial = "".join(_locator(h) for h in dict.fromkeys(hosts))
    builtin = f"""
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>{_locator(local)}</metatrafficUnicastLocatorList>
          <initialPeersList>{initial}</initialPeersList>"""
    return _profile(local, builtin)


def server_profile(local: str, port: int = SERVER_PORT) -> str:
    local = _ip(local)
    builtin = f"""
          <discovery_config><discoveryProtocol>SERVER</discoveryProtocol></discovery_config>
          <metatrafficUnicastLocatorList>{_locator(local, port)}</metatrafficUnicastLocatorList>"""
    return _profile(local, builtin, prefix=f"\n        <prefix>{SERVER_PREFIX}</prefix>")


def client_profile(local: str, server: str, port: int = SERVER_PORT) -> str:
    local, server = _ip(local), _ip(server)
    remote = _locator(server, port)
    builtin = f"""
          <discovery_config>
            <discoveryProtocol>CLIENT</discoveryProtocol>
            <discoveryServersList>
              <RemoteServer prefix="{SERVER_PREFIX}">
                <metatrafficUnicastLocatorList>{remote}</metatrafficUnicastLocatorList>
              </RemoteServer>
            </discoveryServersList>
          </discovery_config>
          <metatrafficUnicastLocatorList>{_locator(local)}</metatrafficUnicastLocatorList>"""
    return _profile(local, builtin)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="dsposer dds-profile", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="kind", required=True)
    peers = sub.add_parser("peers", help="unicast discovery between listed hosts")
    peers.add_argument("--local", required=True, help="this host's address on that network")
    peers.add_argument("--peer", action="append", required=True, help="another host (repeat)")
    server = sub.add_parser("server", help="a discovery server on this host")
    server.add_argument("--local", required=True)
    server.add_argument("--port", type=int, default=SERVER_PORT)
    client = sub.add_parser("client", help="a client of a discovery server")
    client.add_argument("--local", required=True)
    client.add_argument("--server", required=True, help="the server's address")
    client.add_argument("--port", type=int, default=SERVER_PORT)
    args = p.parse_args(argv)
    try:
        if args.kind == "peers":
            text = peers_profile(args.local, args.peer)
        elif args.kind == "server":
            text = server_profile(args.local, args.port)
        else:
            text = client_profile(args.local, args.server, args.port)
    except DsposerError as err:
        print(f"dsposer dds-profile: error: {err}", file=sys.stderr)
        return 2
    sys.stdout.write(text)
    return 0
