"""Network-namespace helpers for test_netns.py: a private network of "hosts" on one machine.

One network namespace per host (the world + recorder host, one per agent) and one for the switch.
Every host namespace holds one end of a veth pair (``fcnet0``, address ``10.251.<x>.<h>/24``); the
other end (``fcw`` for the world host, ``fca<i>`` for agent i) lies in the switch namespace. The
veth pairs are created inside the namespaces (``ip -n``), so the root namespace never holds one of
their interfaces; no namespace has a default route, so nothing can be sent outside them.

The switch is either the kernel's (a bridge ``fcbr`` in the switch namespace, delays by
``tc netem`` on the agents' ``fcnet0``), or, for kernels without ``sch_netem``, the user-space
``delay switch`` of this module (``python netns.py switch ...``, run inside the switch namespace):
a learning L2 switch over AF_PACKET sockets that holds every frame an agent sends for a fixed
delay before forwarding it, i.e. the same as ``netem delay`` on the agent's egress.

DDS: every process gets a Fast DDS XML profile with only a UDPv4 transport (no shared memory:
the namespaces share /dev/shm), unicast discovery to a static list of the hosts' addresses
(``initialPeersList``) and no multicast locator, with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so
that rmw_fastrtps applies the profile as it is. (Jazzy's rcl does not read ROS_STATIC_PEERS when the
range is OFF, and rmw_fastrtps then caps a participant at one known participant; with LOCALHOST it
installs its own shared-memory transport.)

Also the pcap reading used to prove that RTPS user data crossed the veths and never reached the
root namespace.
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import json
import os
import pathlib
import random
import re
import selectors
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

__all__ = [
    "AGENT_PORT_PREFIX",
    "BRIDGE",
    "HOST_IFACE",
    "SWITCH_READY",
    "WORLD_PORT",
    "Layout",
    "NetnsProcesses",
    "RtpsCount",
    "add_netem_delay",
    "create_network",
    "delete_namespaces",
    "fastdds_profile",
    "link_bytes",
    "make_bridge",
    "netem_available",
    "parse_rtps",
    "read_pcap_frames",
    "remove_bridge",
    "run_ip",
    "switch_main",
]

SUBNET_PREFIX = "10.251"
PREFIX_LEN = 24
WORLD_HOST = 1  # world + recorder host: 10.251.<x>.1; agent i: 10.251.<x>.(1 + i)
HOST_IFACE = "fcnet0"
WORLD_PORT = "fcw"
AGENT_PORT_PREFIX = "fca"
BRIDGE = "fcbr"
NS_PREFIX = "flycam"
MAX_AGENTS = 200
SUBNET_THIRD_OCTETS = 250
CMD_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 10.0
POLL_S = 0.05
SNAPLEN = 512  # bytes kept of a captured frame: headers and the first RTPS submessages
SWITCH_READY = "delay switch ready"

# Fast DDS discovery, as launch_scripts/fastdds_profile.xml: more initial announcements
INITIAL_ANNOUNCEMENTS = 30
ANNOUNCEMENT_PERIOD_NS = 100_000_000
MAX_INITIAL_PEERS_RANGE = 4  # participant ids probed per peer address (world host runs 2)

# Ethernet / IPv4 / UDP / RTPS wire format
ETH_HEADER = 14
ETHERTYPE_IPV4 = 0x0800
ETH_P_ALL = 0x0003
IPPROTO_UDP = 17
UDP_HEADER = 8
UDP_CHECKSUM_OFFSET = 6
IP_FRAGMENT_OFFSET_MASK = 0x1FFF
RTPS_MAGIC = b"RTPS"
RTPS_HEADER = 20
SUBMESSAGE_HEADER = 4
SUBMESSAGE_DATA = 0x15
SUBMESSAGE_DATA_FRAG = 0x16
WRITER_ID_OFFSET = 8  # in a DATA / DATA_FRAG body: extraFlags(2) octetsToInlineQos(2) readerId(4)
USER_WRITER_KINDS = (0x02, 0x03)  # RTPS entityKind of user-defined writers (with / without key)
FLAG_LITTLE_ENDIAN = 0x01
MAX_FRAME = 65536 + ETH_HEADER

# pcap (classic, as tcpdump -w writes it)
PCAP_MAGICS = {b"\xd4\xc3\xb2\xa1": "<", b"\xa1\xb2\xc3\xd4": ">", b"\x4d\x3c\xb2\xa1": "<", b"\xa1\xb2\x3c\x4d": ">"}
PCAP_HEADER = 24
PCAP_RECORD_HEADER = 16
LINKTYPE_ETHERNET = 1


@dataclass(frozen=True)
class Layout:
    """Names and addresses of one private network: world host, ``n_agents`` agent hosts, a switch.

    ``tag`` makes the namespace names unique (the test's pid); ``subnet`` is the third octet x of
    10.251.x.0/24.
    """

    tag: str
    n_agents: int
    subnet: int

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z0-9]+", self.tag):
            raise ValueError(f"tag must be alphanumeric, got {self.tag!r}")
        if not 1 <= self.n_agents <= MAX_AGENTS:
            raise ValueError(f"n_agents must be in 1..{MAX_AGENTS}, got {self.n_agents}")
        if not 0 <= self.subnet <= SUBNET_THIRD_OCTETS:
            raise ValueError(f"subnet (third octet) must be in 0..{SUBNET_THIRD_OCTETS}, got {self.subnet}")

    @property
    def switch_ns(self) -> str:
        return f"{NS_PREFIX}-{self.tag}-br"

    @property
    def world_ns(self) -> str:
        return f"{NS_PREFIX}-{self.tag}-w"

    def agent_ns(self, i: int) -> str:
        """Namespace of agent i (1-based)."""
        self._check_agent(i)
        return f"{NS_PREFIX}-{self.tag}-a{i}"

    def address(self, host: int) -> str:
        """IPv4 address of host h (1 = world, 1 + i = agent i), without the prefix length."""
        return f"{SUBNET_PREFIX}.{self.subnet}.{host}"

    @property
    def world_address(self) -> str:
        return self.address(WORLD_HOST)

    def agent_address(self, i: int) -> str:
        self._check_agent(i)
        return self.address(WORLD_HOST + i)

    def agent_port(self, i: int) -> str:
        """Switch-side veth of agent i."""
        self._check_agent(i)
        return f"{AGENT_PORT_PREFIX}{i}"

    @property
    def cidr(self) -> str:
        return f"{SUBNET_PREFIX}.{self.subnet}.0/{PREFIX_LEN}"

    def hosts(self) -> list[tuple[str, str, str]]:
        """(namespace, address, switch-side port) of every host, world first."""
        rows = [(self.world_ns, self.world_address, WORLD_PORT)]
        rows += [(self.agent_ns(i), self.agent_address(i), self.agent_port(i)) for i in range(1, self.n_agents + 1)]
        return rows

    def namespaces(self) -> list[str]:
        return [self.switch_ns] + [ns for ns, _, _ in self.hosts()]

    def _check_agent(self, i: int) -> None:
        if not 1 <= i <= self.n_agents:
            raise ValueError(f"agent index must be in 1..{self.n_agents}, got {i}")


def run_ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run one ``ip``/``tc``/... command (argv), raising with its stderr when it fails and check is set."""
    result = subprocess.run(list(args), capture_output=True, text=True, timeout=CMD_TIMEOUT_S, check=False)
    if check and result.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({result.returncode}): {result.stderr.strip()}")
    return result


def _in_ns(ns: str, *args: str) -> list[str]:
    return ["ip", "netns", "exec", ns, *args]


def _disable_ipv6(ns: str) -> None:
    # no IPv6 link-local chatter (router solicitations, ND) on the private network
    run_ip(*_in_ns(ns, "sh", "-c", "echo 1 > /proc/sys/net/ipv6/conf/all/disable_ipv6; "
                                   "echo 1 > /proc/sys/net/ipv6/conf/default/disable_ipv6"), check=False)


def create_network(layout: Layout) -> None:
    """Create the namespaces and veth pairs of ``layout``, addresses up, no route out.

    The switch namespace gets only the switch-side veth ends (no address); call make_bridge or start
    the delay switch to connect them. Raises RuntimeError if a name exists already.
    """
    existing = set(run_ip("ip", "netns", "list").stdout.split())
    clash = [ns for ns in layout.namespaces() if ns in existing]
    if clash:
        raise RuntimeError(f"network namespaces exist already: {clash}")
    for ns in layout.namespaces():
        run_ip("ip", "netns", "add", ns)
        _disable_ipv6(ns)
        run_ip("ip", "-n", ns, "link", "set", "lo", "up")
    for ns, address, port in layout.hosts():
        # created inside the switch namespace, the peer straight into the host namespace
        run_ip("ip", "-n", layout.switch_ns, "link", "add", port, "type", "veth", "peer", "name", HOST_IFACE,
               "netns", ns)
        run_ip("ip", "-n", ns, "addr", "add", f"{address}/{PREFIX_LEN}", "dev", HOST_IFACE)
        run_ip("ip", "-n", ns, "link", "set", HOST_IFACE, "up")
        run_ip("ip", "-n", layout.switch_ns, "link", "set", port, "up")


def make_bridge(layout: Layout) -> None:
    """Connect every switch-side veth to a kernel bridge in the switch namespace."""
    ns = layout.switch_ns
    run_ip("ip", "-n", ns, "link", "add", BRIDGE, "type", "bridge")
    for _, _, port in layout.hosts():
        run_ip("ip", "-n", ns, "link", "set", port, "master", BRIDGE)
    run_ip("ip", "-n", ns, "link", "set", BRIDGE, "up")


def remove_bridge(layout: Layout) -> None:
    """Delete the kernel bridge (its ports stay, unconnected)."""
    run_ip("ip", "-n", layout.switch_ns, "link", "del", BRIDGE)


def netem_available(tag: str) -> bool:
    """True when this kernel has sch_netem (probed on a veth in a throwaway namespace ``flycam-<tag>-probe``)."""
    ns = f"{NS_PREFIX}-{tag}-probe"
    run_ip("ip", "netns", "add", ns)
    try:
        run_ip("ip", "-n", ns, "link", "add", "p0", "type", "veth", "peer", "name", "p1")
        return run_ip("ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", "p0", "root", "netem", "delay", "1ms",
                      check=False).returncode == 0
    finally:
        run_ip("ip", "netns", "del", ns, check=False)


def add_netem_delay(layout: Layout, delay_ms: float) -> None:
    """``tc qdisc replace dev fcnet0 root netem delay <d>ms`` in every agent namespace (agent egress)."""
    if delay_ms < 0:
        raise ValueError(f"delay_ms must be >= 0, got {delay_ms}")
    for i in range(1, layout.n_agents + 1):
        run_ip(*_in_ns(layout.agent_ns(i), "tc", "qdisc", "replace", "dev", HOST_IFACE, "root", "netem", "delay",
                       f"{delay_ms}ms"))


def delete_namespaces(names: Sequence[str]) -> list[str]:
    """Delete the given namespaces that exist (their veths go with them); returns those still present."""
    for ns in names:
        if ns in run_ip("ip", "netns", "list").stdout.split():
            run_ip("ip", "netns", "del", ns, check=False)
    left = set(run_ip("ip", "netns", "list").stdout.split())
    return [ns for ns in names if ns in left]


def link_bytes(ns: str, iface: str) -> tuple[int, int]:
    """(rx bytes, tx bytes) of interface ``iface`` in namespace ``ns`` (``ip -s -j link``)."""
    stats = json.loads(run_ip("ip", "-n", ns, "-s", "-j", "link", "show", "dev", iface).stdout)[0]["stats64"]
    return int(stats["rx"]["bytes"]), int(stats["tx"]["bytes"])


def fastdds_profile(own_address: str, peers: Sequence[str]) -> str:
    """Fast DDS XML: UDPv4 only on ``own_address`` (no shared memory), unicast discovery of ``peers``.

    No multicast locator: the metatraffic unicast locator is set, the multicast list left empty, and
    every address of ``peers`` (the hosts of the run, own one included) is an initial peer.
    """
    if not peers:
        raise ValueError("peers must name at least one address")
    locator = "<locator><udpv4><address>{}</address></udpv4></locator>"
    peer_list = "".join(locator.format(escape(p)) for p in peers)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>flycam_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>{MAX_INITIAL_PEERS_RANGE}</maxInitialPeersRange>
      <interfaceWhiteList><address>{escape(own_address)}</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="flycam_netns" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>flycam_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>{INITIAL_ANNOUNCEMENTS}</count>
            <period><sec>0</sec><nanosec>{ANNOUNCEMENT_PERIOD_NS}</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
        <metatrafficUnicastLocatorList>{locator.format(escape(own_address))}</metatrafficUnicastLocatorList>
        <initialPeersList>{peer_list}</initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


@dataclass
class NetnsProcesses:
    """Processes started inside namespaces, each its own session and log; stopped by PID."""

    procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    logs: dict[str, pathlib.Path] = field(default_factory=dict)

    def start(self, name: str, ns: str | None, argv: Sequence[str], env: Mapping[str, str],
              log: pathlib.Path) -> int:
        """``ip netns exec NS ARGV`` (just ARGV when ns is None: the root namespace) with environment ``env``,
        output to ``log``; returns the PID."""
        if name in self.procs:
            raise ValueError(f"a process named {name!r} runs already")
        command = list(argv) if ns is None else _in_ns(ns, *argv)
        with log.open("wb") as stream:
            proc = subprocess.Popen(command, env=dict(env), stdout=stream, stderr=subprocess.STDOUT,
                                    start_new_session=True, preexec_fn=_default_sigint)
        self.procs[name], self.logs[name] = proc, log
        return proc.pid

    def wait(self, name: str, timeout_s: float) -> int:
        return self.procs[name].wait(timeout=timeout_s)

    def stop(self, names: Sequence[str] | None = None, sig: int = signal.SIGINT) -> dict[str, int]:
        """Signal the named processes (default: all) and their session, wait, then SIGKILL; returns exit codes."""
        chosen = list(self.procs) if names is None else list(names)
        for name in chosen:
            _signal_group(self.procs[name], sig)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        codes = {}
        for name in chosen:
            proc = self.procs[name]
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGKILL)
                proc.wait()
            _signal_group(proc, signal.SIGKILL)  # anything the process left in its session
            codes[name] = proc.returncode
            del self.procs[name]
        return codes

    def wait_for_line(self, name: str, text: str, timeout_s: float) -> None:
        """Wait until the log of ``name`` holds ``text``; RuntimeError if it exits or times out first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.logs[name].read_text(errors="replace"):
                return
            if self.procs[name].poll() is not None:
                break
            time.sleep(POLL_S)
        raise RuntimeError(f"{name} did not log {text!r} within {timeout_s} s: "
                           f"{self.logs[name].read_text(errors='replace')[-500:]}")

    def start_capture(self, name: str, ns: str | None, iface: str, pcap: pathlib.Path, log: pathlib.Path) -> None:
        """tcpdump on ``iface`` (first SNAPLEN bytes of every frame) into ``pcap``, waiting until it listens."""
        self.start(name, ns, ["tcpdump", "-i", iface, "-n", "-U", "-s", str(SNAPLEN), "-w", str(pcap)],
                   dict(os.environ), log)
        self.wait_for_line(name, "listening on", CMD_TIMEOUT_S)

    def stop_capture(self, name: str) -> int:
        """Stop a capture; returns the count tcpdump reports ("N packets captured")."""
        self.stop([name])
        match = re.search(r"(\d+) packets? captured", self.logs[name].read_text(errors="replace"))
        if match is None:
            raise RuntimeError(f"{name}: tcpdump reported no capture count")
        return int(match.group(1))

    def tail(self, chars: int = 1500) -> str:
        return "\n".join(f"--- {name}\n{path.read_text(errors='replace')[-chars:]}" for name, path in self.logs.items())


def _default_sigint() -> None:
    # a shell without job control starts background commands with SIGINT ignored, and an ignored
    # signal stays ignored across exec: give the child the default, so that stop() can use SIGINT
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)  # the session started for this PID (start_new_session)


# ---------------------------------------------------------------- pcap and RTPS


@dataclass(frozen=True)
class Frame:
    """One IPv4 frame: source and destination address, the UDP payload (b"" if none or not a first fragment)
    and the frame's captured bytes."""

    src: str
    dst: str
    udp_payload: bytes
    raw: bytes


def read_pcap_frames(path: pathlib.Path) -> tuple[int, list[Frame], list[bytes]]:
    """(number of records, IPv4 frames, non-IPv4 frames) of a classic Ethernet pcap file written by tcpdump -w."""
    data = path.read_bytes()
    if len(data) < PCAP_HEADER or data[:4] not in PCAP_MAGICS:
        raise ValueError(f"{path}: not a classic pcap file ({len(data)} bytes, magic {data[:4]!r})")
    order = PCAP_MAGICS[data[:4]]
    linktype = struct.unpack_from(f"{order}I", data, 20)[0] & 0x0FFFFFFF
    if linktype != LINKTYPE_ETHERNET:
        raise ValueError(f"{path}: link type {linktype}, expected Ethernet ({LINKTYPE_ETHERNET})")
    frames: list[Frame] = []
    others: list[bytes] = []
    records, offset = 0, PCAP_HEADER
    while offset + PCAP_RECORD_HEADER <= len(data):
        captured = struct.unpack_from(f"{order}I", data, offset + 8)[0]
        frame = data[offset + PCAP_RECORD_HEADER: offset + PCAP_RECORD_HEADER + captured]
        offset += PCAP_RECORD_HEADER + captured
        records += 1
        parsed = _parse_ipv4(frame)
        if parsed is not None:
            frames.append(parsed)
        else:
            others.append(frame)
    return records, frames, others


def _parse_ipv4(frame: bytes) -> Frame | None:
    if len(frame) < ETH_HEADER + 20 or struct.unpack_from(">H", frame, 12)[0] != ETHERTYPE_IPV4:
        return None
    ip = ETH_HEADER
    header = (frame[ip] & 0x0F) * 4
    src = socket.inet_ntoa(frame[ip + 12: ip + 16])
    dst = socket.inet_ntoa(frame[ip + 16: ip + 20])
    first_fragment = struct.unpack_from(">H", frame, ip + 6)[0] & IP_FRAGMENT_OFFSET_MASK == 0
    payload = b""
    if frame[ip + 9] == IPPROTO_UDP and first_fragment:
        payload = frame[ip + header + UDP_HEADER:]
    return Frame(src, dst, payload, frame)


@dataclass(frozen=True)
class RtpsCount:
    """RTPS datagrams of one source: all of them, and those carrying user data (DATA / DATA_FRAG of a user writer)."""

    datagrams: int
    user_data: int


def _has_user_data(message: bytes) -> bool:
    offset = RTPS_HEADER
    while offset + SUBMESSAGE_HEADER <= len(message):
        kind, flags = message[offset], message[offset + 1]
        length = struct.unpack_from("<H" if flags & FLAG_LITTLE_ENDIAN else ">H", message, offset + 2)[0]
        body = offset + SUBMESSAGE_HEADER
        if (kind in (SUBMESSAGE_DATA, SUBMESSAGE_DATA_FRAG) and body + WRITER_ID_OFFSET + 4 <= len(message)
                and message[body + WRITER_ID_OFFSET + 3] in USER_WRITER_KINDS):
            return True
        if length == 0:  # the last submessage runs to the end of the message
            break
        offset = body + length
    return False


def parse_rtps(frames: Sequence[Frame]) -> dict[str, RtpsCount]:
    """RTPS datagrams per source address (a datagram whose UDP payload starts with b"RTPS")."""
    totals: dict[str, list[int]] = {}
    for frame in frames:
        if frame.udp_payload[:4] != RTPS_MAGIC:
            continue
        row = totals.setdefault(frame.src, [0, 0])
        row[0] += 1
        row[1] += int(_has_user_data(frame.udp_payload))
    return {src: RtpsCount(d, u) for src, (d, u) in totals.items()}


# ---------------------------------------------------------------- user-space delay switch


@dataclass
class _PortStats:
    rx_frames: int = 0
    rx_bytes: int = 0
    tx_frames: int = 0
    rtps_rx: int = 0
    lost: int = 0
    send_errors: int = 0


def _forwardable(frame: bytearray) -> bytearray:
    """Zero the UDP checksum of an IPv4 first fragment: the sender's veth leaves it to "hardware" (the frame we
    read holds only the pseudo-header sum), and 0 means "no checksum" in IPv4."""
    if len(frame) >= ETH_HEADER + 20 and struct.unpack_from(">H", frame, 12)[0] == ETHERTYPE_IPV4:
        ip = ETH_HEADER
        header = (frame[ip] & 0x0F) * 4
        first = struct.unpack_from(">H", frame, ip + 6)[0] & IP_FRAGMENT_OFFSET_MASK == 0
        at = ip + header + UDP_CHECKSUM_OFFSET
        if frame[ip + 9] == IPPROTO_UDP and first and len(frame) >= at + 2:
            frame[at: at + 2] = b"\x00\x00"
    return frame


def run_switch(ports: Mapping[str, float], *, loss: float, seed: int, stats_path: pathlib.Path) -> None:
    """Learning L2 switch over the given interfaces; a frame received on port p waits ports[p] seconds
    (and is dropped with probability ``loss`` if ports[p] > 0), like netem on the sender's egress.

    Runs until SIGINT/SIGTERM, then writes per-port counters to ``stats_path`` (JSON).
    """
    if not 0.0 <= loss < 1.0:
        raise ValueError(f"loss must be in [0, 1), got {loss}")
    bad = {p: d for p, d in ports.items() if d < 0}
    if bad:
        raise ValueError(f"delays must be >= 0 s, got {bad}")
    rng = random.Random(seed)
    selector = selectors.DefaultSelector()
    sockets: dict[str, socket.socket] = {}
    stats = {p: _PortStats() for p in ports}
    for port in ports:
        sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        sock.bind((port, ETH_P_ALL))
        sock.setblocking(False)
        sockets[port] = sock
        selector.register(sock, selectors.EVENT_READ, port)
    macs: dict[bytes, str] = {}
    queue: list[tuple[float, int, str, bytes]] = []  # (due, sequence, source port, frame)
    sequence = 0

    def forward(source: str, frame: bytes) -> None:
        destination = macs.get(frame[:6])
        targets = [destination] if destination is not None and not frame[0] & 1 else list(ports)
        for target in targets:
            if target == source:
                continue
            try:
                sockets[target].send(frame)
                stats[target].tx_frames += 1
            except OSError:
                stats[target].send_errors += 1

    def stop(signum: int, _frame: object) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(SWITCH_READY, flush=True)
    try:
        while True:
            timeout = max(0.0, queue[0][0] - time.monotonic()) if queue else None
            for key, _ in selector.select(timeout):
                port = key.data
                sock = sockets[port]
                while True:
                    try:
                        data, address = sock.recvfrom(MAX_FRAME)
                    except BlockingIOError:
                        break
                    if address[2] == socket.PACKET_OUTGOING:
                        continue  # our own transmission on this port
                    row = stats[port]
                    row.rx_frames += 1
                    row.rx_bytes += len(data)
                    parsed = _parse_ipv4(data)
                    row.rtps_rx += int(parsed is not None and parsed.udp_payload[:4] == RTPS_MAGIC)
                    macs[data[6:12]] = port
                    frame = bytes(_forwardable(bytearray(data)))
                    delay = ports[port]
                    if delay <= 0.0:
                        forward(port, frame)
                    elif loss > 0.0 and rng.random() < loss:
                        row.lost += 1
                    else:
                        heapq.heappush(queue, (time.monotonic() + delay, sequence, port, frame))
                        sequence += 1
            now = time.monotonic()
            while queue and queue[0][0] <= now:
                _, _, port, frame = heapq.heappop(queue)
                forward(port, frame)
    finally:
        stats_path.write_text(json.dumps({p: vars(s) for p, s in stats.items()}, indent=1))
        for sock in sockets.values():
            sock.close()


def switch_main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``netns.py switch --stats FILE [--loss P] [--seed S] --port IFACE:DELAY_MS ...``."""
    parser = argparse.ArgumentParser(prog="netns.py switch", description="user-space L2 switch with egress delay")
    parser.add_argument("--port", action="append", required=True, help="IFACE:DELAY_MS (repeatable)")
    parser.add_argument("--stats", type=pathlib.Path, required=True)
    parser.add_argument("--loss", type=float, default=0.0, help="drop probability of delayed ports' frames")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    ports = {}
    for spec in args.port:
        name, _, delay = spec.partition(":")
        try:
            ports[name] = float(delay or 0.0) / 1000.0
        except ValueError:
            parser.error(f"--port wants IFACE:DELAY_MS, got {spec!r}")
    with contextlib.suppress(SystemExit):  # SIGINT/SIGTERM end the switch; its stats are written
        run_switch(ports, loss=args.loss, seed=args.seed, stats_path=args.stats)
    return 0


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] != "switch":
        sys.exit("usage: netns.py switch --stats FILE --port IFACE:DELAY_MS ...")
    sys.exit(switch_main(sys.argv[2:]))
