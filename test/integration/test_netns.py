"""Agents on separate hosts: the world + recorder and each of N = 6 agents in its own network namespace.

Opt-in (root and FLYCAM_NETNS=1; needs ip, tc and tcpdump):

    FLYCAM_NETNS=1 launch_scripts/run_tests.sh test/integration/test_netns.py -s

Builds a private network with test/integration/netns.py (namespaces flycam-<pid>-w, -a1..-a6 and a
switch namespace -br; veths made inside the namespaces; 10.251.<x>.0/24; no default route anywhere;
the root namespace is not connected). Every process runs with ``ip netns exec`` and a Fast DDS
profile with only UDPv4 (no shared memory, which would silently join the namespaces through
/dev/shm) and unicast discovery of the 7 host addresses; the same ROS_DOMAIN_ID for all.

Runs LT, N = 6, projection camera, 200 steps: on a kernel bridge without delay, then with 10 and
50 ms on every agent's egress (tc netem where the kernel has sch_netem, else the user-space delay
switch of netns.py, which also gets a 0 ms run of its own). Each run must finish with a bag and the
judge's summary. Proofs that the data crossed the network: a capture on the world host's veth
sees user-data RTPS datagrams (DATA of a user writer) from every agent address, at least
MIN_USER_DATA_PER_STEP per step; and with a delay d the run takes at least 3 d per step (each step
needs three agent-sent hops: predicted -> consensus -> goal). Proof that nothing left: a capture on
the root namespace's default interface sees no RTPS and no frame of the private subnet. Prints
the table of view ratio and steps/s. Everything made is removed in a finally (processes by PID).
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil
import socket
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import pytest

from .netns import (
    HOST_IFACE,
    SWITCH_READY,
    WORLD_PORT,
    Frame,
    Layout,
    NetnsProcesses,
    add_netem_delay,
    create_network,
    delete_namespaces,
    fastdds_profile,
    link_bytes,
    make_bridge,
    netem_available,
    parse_rtps,
    read_pcap_frames,
    remove_bridge,
    run_ip,
)

N = 6
STEPS = 200
DELAYS_MS = (10.0, 50.0)
ROUNDS_PER_STEP = 3  # agent-sent hops per lockstep step: predicted, consensus, goal
MIN_USER_DATA_PER_STEP = 2  # user-data datagrams per step from each agent to the world host (goal, detection, ...)
START_TIMEOUT_S = 120.0
RUN_TIMEOUT_S = 400.0
JUDGE_TIMEOUT_S = 120.0
SWITCH_START_S = 20.0
SUBNET_OCTETS = 250
MS = 1e-3
KIB = 1024
NETNS_SCRIPT = pathlib.Path(__file__).with_name("netns.py")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
RUN_COMPLETE = re.compile(r"run complete: (\d+) steps in ([0-9.]+) s \(([0-9.]+) steps/s")
NORMAL_EXIT = (0, 130, -2)  # SIGINT: handled, by the shell convention, or by the signal


@dataclass(frozen=True)
class RunResult:
    """One formation run across the namespaces."""

    switch: str  # "bridge+netem", "bridge" or "user switch"
    delay_ms: float
    steps: int
    wall_s: float
    steps_per_s: float
    view_ratio: float
    user_data_min: int  # fewest user-data RTPS datagrams of one agent seen on the world host's veth
    agent_kib: float  # mean rx + tx through an agent's veth [KiB]


def _skip_reason() -> str | None:
    if os.environ.get("FLYCAM_NETNS") != "1":
        return "opt-in: set FLYCAM_NETNS=1 (and run as root) to run the network-namespace test"
    if os.geteuid() != 0:
        return "needs root (network namespaces) and FLYCAM_NETNS=1"
    missing = [tool for tool in ("ip", "tc", "tcpdump") if shutil.which(tool) is None]
    return f"missing tools: {', '.join(missing)}" if missing else None


def _default_interface() -> str | None:
    for line in run_ip("ip", "route", "show", "default").stdout.splitlines():
        words = line.split()
        if "dev" in words:
            return words[words.index("dev") + 1]
    return None


def _child_env(ros_env: dict[str, str], profile: pathlib.Path) -> dict[str, str]:
    env = {k: v for k, v in ros_env.items() if k not in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY")}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"  # rmw_fastrtps applies the XML profile unchanged
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"  # also without the profile: no shared memory
    return env


def _write_profiles(layout: Layout, directory: pathlib.Path) -> dict[str, pathlib.Path]:
    peers = [address for _, address, _ in layout.hosts()]
    profiles = {}
    for ns, address, _ in layout.hosts():
        path = directory / f"fastdds-{ns}.xml"
        path.write_text(fastdds_profile(address, peers))
        profiles[ns] = path
    return profiles


def _run(layout: Layout, params: pathlib.Path, out: pathlib.Path, ros_env: dict[str, str], *, switch: str,
         delay_ms: float) -> RunResult:
    out.mkdir(parents=True)
    logs = out / "logs"
    logs.mkdir()
    profiles = _write_profiles(layout, out)
    ros = ["--ros-args", "--params-file", str(params), "-p", "use_sim_time:=true"]
    python = sys.executable
    procs = NetnsProcesses()
    before = {i: link_bytes(layout.agent_ns(i), HOST_IFACE) for i in range(1, N + 1)}
    try:
        procs.start_capture("capture", layout.world_ns, HOST_IFACE, out / "world.pcap", logs / "tcpdump.log")
        world_env = _child_env(ros_env, profiles[layout.world_ns])
        procs.start("recorder", layout.world_ns, [python, "-m", "flycam_tools.recorder", "--out", str(out / "bag"),
                                                  *ros], world_env, logs / "recorder.log")
        for i in range(1, N + 1):
            ns = layout.agent_ns(i)
            procs.start(f"fc{i}", ns, [python, "-m", "flycam_agent.ros.node", *ros, "-r", f"__ns:=/fc{i}"],
                        _child_env(ros_env, profiles[ns]), logs / f"fc{i}.log")
        procs.start("world", layout.world_ns, [python, "-m", "flycam_world.ros.node", *ros, "-p",
                                               f"start_timeout:={START_TIMEOUT_S}"], world_env, logs / "world.log")
        try:
            world_rc = procs.wait("world", RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{switch} {delay_ms} ms: the world did not finish in {RUN_TIMEOUT_S} s\n"
                                 f"{procs.tail()}") from None
        assert world_rc == 0, f"{switch} {delay_ms} ms: world exited with {world_rc}\n{procs.tail()}"
        codes = procs.stop([f"fc{i}" for i in range(1, N + 1)] + ["recorder"])
        assert codes["recorder"] in NORMAL_EXIT, f"recorder exited with {codes['recorder']}\n{procs.tail()}"
        captured = procs.stop_capture("capture")
    finally:
        procs.stop()
    after = {i: link_bytes(layout.agent_ns(i), HOST_IFACE) for i in range(1, N + 1)}

    judged = subprocess.run(
        ["ip", "netns", "exec", layout.world_ns, python, "-m", "flycam_tools.judge", str(out / "bag"), "--out",
         str(out / "judge"), "--summary", str(out / "summary.json")],
        capture_output=True, text=True, timeout=JUDGE_TIMEOUT_S, check=False, env=ros_env)
    assert judged.returncode == 0, f"judge failed: {judged.stdout}\n{judged.stderr}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == STEPS and summary["n_cameras"] == N, summary

    match = RUN_COMPLETE.search((logs / "world.log").read_text())
    assert match is not None, "the world logged no 'run complete' line"
    steps, wall_s, steps_per_s = int(match.group(1)), float(match.group(2)), float(match.group(3))
    assert steps == STEPS

    records, frames, _ = read_pcap_frames(out / "world.pcap")
    assert records == captured, f"pcap holds {records} frames, tcpdump captured {captured}"
    rtps = parse_rtps(frames)
    user_data = [rtps[layout.agent_address(i)].user_data if layout.agent_address(i) in rtps else 0
                 for i in range(1, N + 1)]
    # user data crossed the bridge from every agent, step after step (no shared memory shortcut)
    assert min(user_data) >= MIN_USER_DATA_PER_STEP * STEPS, (
        f"user-data RTPS datagrams per agent seen on the world host's veth: {user_data}")
    # and went through the delay: each step waits for three agent-sent hops
    assert wall_s >= STEPS * ROUNDS_PER_STEP * delay_ms * MS, (
        f"{STEPS} steps in {wall_s} s is faster than {ROUNDS_PER_STEP} x {delay_ms} ms per step")
    moved = [sum(after[i]) - sum(before[i]) for i in range(1, N + 1)]
    return RunResult(switch, delay_ms, steps, wall_s, steps_per_s, float(summary["view_ratio_mean"]),
                     min(user_data), sum(moved) / len(moved) / KIB)


def _table(results: list[RunResult]) -> str:
    rows = ["| switch | agent egress delay [ms] | view ratio (mean) | steps/s | wall [s] | "
            "min user-data datagrams agent->world host | mean KiB per agent veth |",
            "|---|---|---|---|---|---|---|"]
    rows += [f"| {r.switch} | {r.delay_ms:g} | {r.view_ratio:.4f} | {r.steps_per_s:.1f} | {r.wall_s:.1f} | "
             f"{r.user_data_min} | {r.agent_kib:.0f} |" for r in results]
    return "\n".join(rows)


def _start_switch(procs: NetnsProcesses, layout: Layout, delay_ms: float, out: pathlib.Path) -> None:
    ports = [f"--port={WORLD_PORT}:0"] + [f"--port={layout.agent_port(i)}:{delay_ms}" for i in range(1, N + 1)]
    procs.start("switch", layout.switch_ns, [sys.executable, str(NETNS_SCRIPT), "switch", "--stats",
                                             str(out / "switch-stats.json"), *ports], dict(os.environ),
                out / "switch.log")
    procs.wait_for_line("switch", SWITCH_READY, SWITCH_START_S)


def _check_isolated(layout: Layout) -> None:
    for ns in layout.namespaces():
        assert run_ip("ip", "-n", ns, "route", "show", "default").stdout.strip() == "", f"{ns} has a default route"
        routes = run_ip("ip", "-n", ns, "-4", "route", "show").stdout
        assert all(line.startswith(layout.cidr) for line in routes.splitlines()), f"{ns}: route out: {routes}"
    # the private subnet and our interfaces exist only inside the namespaces
    root = run_ip("ip", "-4", "addr", "show").stdout
    assert f"{'.'.join(layout.cidr.split('.')[:3])}." not in root, f"root namespace holds {layout.cidr}: {root}"


SKIP_REASON = _skip_reason()


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.skipif(SKIP_REASON is not None, reason=SKIP_REASON or "")
def test_agents_on_separate_hosts(tmp_path: pathlib.Path, ros_env: dict[str, str]) -> None:
    pid = os.getpid()
    layout = Layout(tag=str(pid), n_agents=N, subnet=pid % SUBNET_OCTETS + 1)
    params = tmp_path / "scenario.yaml"
    subprocess.run([sys.executable, "-m", "flycam_tools.cli", "--scenario", "lt", "--n", str(N), "--camera",
                    "projection", "--set", f"steps={STEPS}", "--out", str(params)], check=True, env=ros_env,
                   cwd=REPO_ROOT, capture_output=True, timeout=JUDGE_TIMEOUT_S)
    root_iface = _default_interface()
    outer = NetnsProcesses()
    results: list[RunResult] = []
    try:
        has_netem = netem_available(f"{pid}")
        create_network(layout)
        _check_isolated(layout)
        if root_iface is not None:
            outer.start_capture("root-capture", None, root_iface, tmp_path / "root.pcap", tmp_path / "root.log")
        make_bridge(layout)
        results.append(_run(layout, params, tmp_path / "bridge-0", ros_env, switch="bridge", delay_ms=0.0))
        if has_netem:
            for delay in DELAYS_MS:
                add_netem_delay(layout, delay)
                results.append(_run(layout, params, tmp_path / f"netem-{delay:g}", ros_env, switch="bridge+netem",
                                    delay_ms=delay))
        else:
            remove_bridge(layout)
            for delay in (0.0, *DELAYS_MS):
                out = tmp_path / f"switch-{delay:g}"
                out.mkdir()
                _start_switch(outer, layout, delay, out)
                try:
                    results.append(_run(layout, params, out / "run", ros_env, switch="user switch", delay_ms=delay))
                finally:
                    outer.stop(["switch"])
                stats = json.loads((out / "switch-stats.json").read_text())
                assert all(stats[layout.agent_port(i)]["rtps_rx"] > 0 for i in range(1, N + 1)), stats
        _check_isolated(layout)
        if root_iface is not None:
            captured = outer.stop_capture("root-capture")
            records, frames, others = read_pcap_frames(tmp_path / "root.pcap")
            assert records == captured, f"root pcap holds {records} frames, tcpdump captured {captured}"
            prefix = ".".join(layout.cidr.split(".")[:3]) + "."
            leaked = [f for f in frames if f.src.startswith(prefix) or f.dst.startswith(prefix)]
            rtps = [f for f in frames if b"RTPS" in f.raw] + [f for f in others if b"RTPS" in f]
            print(f"\nroot namespace {root_iface}: {records} frames during the runs, RTPS: {len(rtps)}, "
                  f"from/to {layout.cidr}: {len(leaked)}")
            assert not rtps and not leaked, "traffic of the private network reached the root namespace"
        print(f"\nnetem in this kernel: {has_netem}; LT, N={N}, projection, {STEPS} steps, "
              f"domain {ros_env['ROS_DOMAIN_ID']}\n{_table(results)}")
    finally:
        outer.stop()
        left = delete_namespaces(layout.namespaces())
        assert not left, f"namespaces not removed: {left}"


def _frame(src: str, dst: str, payload: bytes, fragment_offset: int = 0) -> bytes:
    ip = struct.pack(">BBHHHBBH4s4s", 0x45, 0, 28 + len(payload), 0, fragment_offset, 64, 17, 0,
                     socket.inet_aton(src), socket.inet_aton(dst))
    return b"\x00" * 12 + b"\x08\x00" + ip + struct.pack(">HHHH", 7411, 7413, 8 + len(payload), 0) + payload


def test_rtps_counting_on_synthetic_frames(tmp_path: pathlib.Path) -> None:
    header = b"RTPS\x02\x03\x01\x0f" + b"\x01" * 12
    info_ts = bytes([0x09, 0x01]) + struct.pack("<H", 8) + b"\x00" * 8

    def data(writer_kind: int, little: bool = True) -> bytes:
        body = b"\x00\x00" + (b"\x10\x00" if little else b"\x00\x10") + b"\x00" * 4 + b"\x00\x00\x01" + bytes(
            [writer_kind]) + b"\x00" * 8
        return bytes([0x15, 0x05 if little else 0x04]) + struct.pack("<H" if little else ">H", len(body)) + body

    frames = [
        _frame("10.251.3.2", "10.251.3.1", header + info_ts + data(0x03)),  # user writer, no key
        _frame("10.251.3.2", "10.251.3.1", header + data(0xC2)),  # builtin (discovery) writer
        _frame("10.251.3.3", "10.251.3.1", header + data(0x02, little=False)),  # user writer with key, big endian
        _frame("10.251.3.3", "10.251.3.1", b"not rtps"),
        _frame("10.251.3.3", "10.251.3.1", header + data(0x03), fragment_offset=100),  # later fragment: no UDP
    ]
    body = b"".join(struct.pack("<IIII", 0, 0, len(f), len(f)) + f for f in frames) + struct.pack(
        "<IIII", 0, 0, 3, 3) + b"arp"
    path = tmp_path / "synthetic.pcap"
    path.write_bytes(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1) + body)
    records, parsed, others = read_pcap_frames(path)
    assert (records, len(parsed), others) == (6, 5, [b"arp"])
    counts = parse_rtps(parsed)
    assert {k: (v.datagrams, v.user_data) for k, v in counts.items()} == {"10.251.3.2": (2, 1), "10.251.3.3": (1, 1)}
    assert isinstance(parsed[0], Frame) and parsed[0].src == "10.251.3.2"
    with pytest.raises(ValueError, match="not a classic pcap"):
        (tmp_path / "bad.pcap").write_bytes(b"nope")
        read_pcap_frames(tmp_path / "bad.pcap")


def test_layout_and_profile() -> None:
    layout = Layout(tag="123", n_agents=6, subnet=7)
    assert layout.namespaces() == ["flycam-123-br", "flycam-123-w"] + [f"flycam-123-a{i}" for i in range(1, 7)]
    assert [a for _, a, _ in layout.hosts()] == [f"10.251.7.{h}" for h in range(1, 8)]
    assert layout.agent_port(6) == "fca6" and layout.cidr == "10.251.7.0/24"
    with pytest.raises(ValueError, match=r"agent index must be in 1\.\.6, got 7"):
        layout.agent_ns(7)
    with pytest.raises(ValueError, match="tag must be alphanumeric"):
        Layout(tag="a-b", n_agents=1, subnet=1)
    xml = fastdds_profile("10.251.7.2", [a for _, a, _ in layout.hosts()])
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in xml and "<type>UDPv4</type>" in xml
    assert "SHM" not in xml and "Multicast" not in xml and "239." not in xml
    assert xml.count("<locator>") == 8  # the own metatraffic locator + 7 initial peers
    ET.fromstring(xml)
    with pytest.raises(ValueError, match="peers"):
        fastdds_profile("10.251.7.2", [])
