"""A formation run sends no DDS traffic over the network: everything stays on this machine.

launch_scripts/env.sh sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. This test captures the
default network interface (from ``ip route``) with tcpdump during an N = 12 run and counts the
RTPS/DDS packets: UDP to or from the ports 7400-7700 (the RTPS well-known ports of domains 0
and 1), or any packet whose bytes hold the RTPS magic "RTPS" (every RTPS message starts with it,
whatever the domain: this catches the run's own domain, whose port block 7400 + 250 d may lie in
the ephemeral range where a port rule would also count unrelated traffic). The count must be 0.
The capture is known to be live because tcpdump said "listening on <interface>" before the run
started, and its own closing count of captured packets must equal what the pcap reader parsed.
(No control packet is sent: nothing in this project may send to an address outside the machine.)

Skips cleanly without tcpdump, without root, or without a default route.
"""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import signal
import struct
import subprocess
import time
from dataclasses import dataclass

import pytest

from .runs import run_formation

pytestmark = [pytest.mark.ros]

N = 12
STEPS = 100
RTPS_MAGIC = b"RTPS"
RTPS_WELL_KNOWN_PORTS = range(7400, 7701)
START_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 10.0
POLL_S = 0.05

# pcap file format (classic, either byte order, us or ns stamps)
PCAP_MAGICS = {b"\xd4\xc3\xb2\xa1": "<", b"\xa1\xb2\xc3\xd4": ">", b"\x4d\x3c\xb2\xa1": "<", b"\xa1\xb2\x3c\x4d": ">"}
PCAP_HEADER_BYTES = 24
RECORD_HEADER_BYTES = 16
LINKTYPE_ETHERNET = 1
LINKTYPE_LINUX_SLL = 113
LINKTYPE_LINUX_SLL2 = 276
ETHERTYPE_IPV4 = 0x0800
ETHERTYPE_IPV6 = 0x86DD
ETHERTYPE_VLAN = (0x8100, 0x88A8)
IPPROTO_UDP = 17


@dataclass(frozen=True)
class Packet:
    """One captured frame: its bytes and, for UDP, the ports (else None)."""

    data: bytes
    ports: tuple[int, int] | None


def default_route() -> tuple[str, str | None] | None:
    """(interface, gateway or None) of the default route, from ``ip route``; None without one."""
    if shutil.which("ip") is None:
        return None
    lines = subprocess.run(["ip", "route", "show", "default"], capture_output=True, text=True,
                           check=False).stdout.splitlines()
    for line in lines:
        words = line.split()
        if "dev" in words:
            interface = words[words.index("dev") + 1]
            gateway = words[words.index("via") + 1] if "via" in words else None
            return interface, gateway
    return None


def _udp_ports(frame: bytes, linktype: int) -> tuple[int, int] | None:
    if linktype == LINKTYPE_ETHERNET:
        offset, ethertype = 14, struct.unpack_from(">H", frame, 12)[0] if len(frame) >= 14 else 0
        while ethertype in ETHERTYPE_VLAN and len(frame) >= offset + 4:
            ethertype = struct.unpack_from(">H", frame, offset + 2)[0]
            offset += 4
    elif linktype == LINKTYPE_LINUX_SLL:
        offset, ethertype = 16, struct.unpack_from(">H", frame, 14)[0] if len(frame) >= 16 else 0
    elif linktype == LINKTYPE_LINUX_SLL2:
        offset, ethertype = 20, struct.unpack_from(">H", frame, 0)[0] if len(frame) >= 20 else 0
    else:
        raise AssertionError(f"unexpected pcap link type {linktype}")
    if ethertype == ETHERTYPE_IPV4 and len(frame) >= offset + 20:
        header = (frame[offset] & 0x0F) * 4
        protocol, udp = frame[offset + 9], offset + header
    elif ethertype == ETHERTYPE_IPV6 and len(frame) >= offset + 40:
        protocol, udp = frame[offset + 6], offset + 40  # extension headers are not followed (not used by DDS)
    else:
        return None
    if protocol != IPPROTO_UDP or len(frame) < udp + 4:
        return None
    source, destination = struct.unpack_from(">HH", frame, udp)
    return int(source), int(destination)


def read_pcap(path: pathlib.Path) -> list[Packet]:
    """Every frame of a classic pcap file written by tcpdump -w."""
    data = path.read_bytes()
    assert len(data) >= PCAP_HEADER_BYTES, f"{path}: no pcap header ({len(data)} bytes)"
    order = PCAP_MAGICS.get(data[:4])
    assert order is not None, f"{path}: not a pcap file (magic {data[:4]!r})"
    linktype = struct.unpack_from(f"{order}I", data, 20)[0] & 0x0FFFFFFF
    packets, offset = [], PCAP_HEADER_BYTES
    while offset + RECORD_HEADER_BYTES <= len(data):
        captured = struct.unpack_from(f"{order}I", data, offset + 8)[0]
        frame = data[offset + RECORD_HEADER_BYTES: offset + RECORD_HEADER_BYTES + captured]
        packets.append(Packet(frame, _udp_ports(frame, linktype)))
        offset += RECORD_HEADER_BYTES + captured
    return packets


def is_dds(packet: Packet) -> bool:
    """RTPS magic anywhere in the frame, or UDP from or to the RTPS well-known ports 7400-7700."""
    if RTPS_MAGIC in packet.data:
        return True
    return packet.ports is not None and any(p in RTPS_WELL_KNOWN_PORTS for p in packet.ports)


def test_pcap_reader_and_dds_rule_on_synthetic_frames(tmp_path: pathlib.Path) -> None:
    def udp_frame(sport: int, dport: int, payload: bytes) -> bytes:
        ip = struct.pack(">BBHHHBBH4s4s", 0x45, 0, 28 + len(payload), 0, 0, 64, IPPROTO_UDP, 0,
                         bytes([10, 0, 0, 1]), bytes([10, 0, 0, 2]))
        return b"\x00" * 12 + struct.pack(">H", ETHERTYPE_IPV4) + ip + struct.pack(">HHHH", sport, dport,
                                                                                   8 + len(payload), 0) + payload

    frames = [udp_frame(40000, 7400, b"x"), udp_frame(50000, 53, b"dns"), udp_frame(1, 2, b"..RTPS.."),
              udp_frame(7700, 33000, b"y"), udp_frame(33000, 7701, b"z"),
              b"\x00" * 12 + struct.pack(">H", 0x0806) + b"\x00" * 28]
    body = b"".join(struct.pack("<IIII", 0, 0, len(f), len(f)) + f for f in frames)
    path = tmp_path / "synthetic.pcap"
    path.write_bytes(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, LINKTYPE_ETHERNET) + body)
    packets = read_pcap(path)
    assert [p.ports for p in packets] == [(40000, 7400), (50000, 53), (1, 2), (7700, 33000), (33000, 7701), None]
    assert [is_dds(p) for p in packets] == [True, False, True, True, False, False]


def _wait_listening(process: subprocess.Popen[bytes], log: pathlib.Path) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if "listening on" in log.read_text(errors="replace"):
            return
        if process.poll() is not None:
            pytest.skip(f"tcpdump could not capture: {log.read_text(errors='replace').strip()[-300:]}")
        time.sleep(POLL_S)
    raise AssertionError(f"tcpdump did not start within {START_TIMEOUT_S} s: {log.read_text(errors='replace')}")


def test_a_run_sends_no_dds_packets_on_the_network(tmp_path: pathlib.Path, ros_env: dict[str, str]) -> None:
    if shutil.which("tcpdump") is None:
        pytest.skip("tcpdump is not installed")
    if os.geteuid() != 0:
        pytest.skip("capturing needs root")
    route = default_route()
    if route is None:
        pytest.skip("no default route (ip route): no network interface to watch")
    interface, _gateway = route
    pcap, log = tmp_path / "capture.pcap", tmp_path / "tcpdump.log"
    with log.open("wb") as log_stream:
        tcpdump = subprocess.Popen(["tcpdump", "-i", interface, "-n", "-U", "-w", str(pcap)],
                                   stdout=log_stream, stderr=subprocess.STDOUT)
    try:
        _wait_listening(tcpdump, log)
        run_formation(tmp_path / "run", ["--n", str(N), "--set", f"steps={STEPS}"], env=ros_env)
    finally:
        if tcpdump.poll() is None:
            tcpdump.send_signal(signal.SIGINT)
        try:
            tcpdump.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            tcpdump.kill()
            tcpdump.wait()
    packets = read_pcap(pcap)
    domain_id = int(ros_env["ROS_DOMAIN_ID"])
    dds = [p for p in packets if is_dds(p)]
    print(f"{interface}: {len(packets)} packets captured during an N={N} run of {STEPS} steps "
          f"(domain {domain_id}); DDS/RTPS packets: {len(dds)}")
    assert not dds, f"{len(dds)} DDS packets left the machine, e.g. ports {[p.ports for p in dds[:5]]}"
    match = re.search(r"(\d+) packets? captured", log.read_text(errors="replace"))
    assert match is not None, "tcpdump did not report its capture count"
    assert int(match.group(1)) == len(packets), "the pcap reader missed packets tcpdump captured"
