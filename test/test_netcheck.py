import os
import socket

from dsposer_ros.netcheck import udp_sockets


def test_udp_sockets_reports_each_family_and_address() -> None:
    v4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    v6 = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    try:
        v4.bind(("127.0.0.1", 0))
        v6.bind(("::1", 0))
        found = {(s.family, s.address, s.port) for s in udp_sockets(os.getpid())}
        assert ("udp", "127.0.0.1", v4.getsockname()[1]) in found
        assert ("udp6", "::1", v6.getsockname()[1]) in found
    finally:
        v4.close()
        v6.close()
