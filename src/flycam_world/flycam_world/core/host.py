"""The world side of the topic contract, as a pure state machine: start-up, goals, lockstep, silent drones.

:class:`WorldHost` drives any :class:`~flycam_world.core.world.WorldModel` the way docs/INTERFACES.md
says a world must, with no ROS in it: the ROS world node (:mod:`flycam_world.ros.node`) only turns
messages into calls of :meth:`WorldHost.on_ready`, :meth:`~WorldHost.on_goal` and
:meth:`~WorldHost.on_ack`, calls :meth:`~WorldHost.check_start` and
:meth:`~WorldHost.check_timeout` from its timers (and :meth:`~WorldHost.free_tick` in free-running
mode), and implements a :class:`WorldPort`: publish a step's messages, count a topic's publishers,
log. A bridge to real drones that wants the same handshake can host its own "world" the same way.

Start-up: the host waits until every agent ``fc<i>`` (and, with ``need_recorder``, the recorder, and
any ``extra_ready`` name: e.g. the vehicle bridges of drones flown elsewhere, once airborne at their
start points) has said ready and the world can draw its images; two processes publishing one drone's goal
(duplicate agent ids) make it refuse to start; it starts no sooner than :data:`DISCOVERY_SETTLE_S` after
it was made, so that processes already on the domain are seen. After ``start_timeout`` seconds it
gives up.

Lockstep (``lockstep: true``): step k is published; it is flown as soon as the goals of every drone
that is not silent are in; step k + 1 is published once the recorder has acknowledged step k
(so the recorder's writing overlaps the physics and rendering). A drone whose goal is missing for
``step_timeout`` seconds keeps its last goal and is silent: it is not waited for until its next
goal arrives. Free-running: :meth:`WorldHost.free_tick` flies and publishes one step per call,
whatever has arrived (the node calls it at 25 Hz of wall-clock time). A drone whose goal of step k
is not in when step k is flown is *late* at step k (counted per step and drone,
:attr:`WorldHost.late_goals`, and summed up in the log at the end of the run). It flies the
freshest goal it has, as a flight controller takes the latest setpoint: a goal of an earlier step
that arrived after its own step was flown (counted, :attr:`WorldHost.late_arrivals`, not an
error), else its last goal; the world moves either on from its own step
(:func:`~flycam_world.core.world.kept_goal`).

Goal checks: a goal must come from its own drone's topic (``agent_id``) and be of the step the
world is at or the next; anything else is rejected (logged, counted), and the run goes on.

Pure Python (no rclpy, no pybullet); time from an injectable monotonic clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from flycam_agent.common.contract import RECORDER_NODE, ready_name
from flycam_agent.common.geometry import FloatArray
from flycam_agent.common.wait_clock import WaitClock
from flycam_world.core.world import DroneGoal, WorldModel, WorldObservation

__all__ = ["EXIT_FAILED_START", "EXIT_OK", "StepProfile", "WorldHost", "WorldPort"]

EXIT_OK = 0
EXIT_FAILED_START = 1
DISCOVERY_SETTLE_S = 3.5
"""[s] the start waits at least this long after the host is made, checking for duplicate agent ids: a
process already on the domain (a second agent with a taken id) is then in the graph, not only the ones
that said ready first. A participant older than its initial announcements (3 s here) announces itself
every 3 s (Fast DDS's default announcement period): a rogue agent that had been on the domain for 5 s
said ready 1.2 s after the run's own agents, 0.8 s after a world had started without seeing it. One
period and a margin covers it."""
_MS_PER_S = 1000.0


class WorldPort(Protocol):
    """What the host needs from its transport (the ROS node, or a test)."""

    def publish_observation(self, observation: WorldObservation) -> None:
        """Publish the clock, every drone's small messages and the ground truth of a step."""

    def publish_image(self, step: int, agent_id: int, image: NDArray[np.uint8]) -> None:
        """Publish one camera image of step ``step``."""

    def goal_publishers(self, agent_id: int) -> int:
        """How many processes publish drone ``agent_id``'s goal (more than one: a duplicate id)."""

    def log(self, level: str, message: str) -> None:
        """Log one line (``level``: "info", "warning" or "error")."""


class StepProfile:
    """Seconds per phase of the stepping, summed over a run: wall clock (``time.perf_counter``) and
    the CPU time of the host's thread in it (``time.thread_time``; wall minus CPU is waiting or
    being preempted).

    Phases: ``fly`` (World.apply: controller and physics, then handing the next step to the
    render pool), ``sense`` (odometry, neighbours, ground truth), ``images`` (waiting for images:
    rendering in serial mode), ``publish`` (building and publishing messages), ``agents`` (from
    the end of publishing to the last goal), ``recorder`` (after flying, waiting for the
    recorder's acknowledgement).
    """

    PHASES = ("fly", "sense", "images", "publish", "agents", "recorder")

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(self.PHASES, 0.0)
        self.cpu_seconds = dict.fromkeys(self.PHASES, 0.0)
        self.steps = 0
        self._mark = time.perf_counter()
        self._mark_cpu = time.thread_time()

    def add(self, phase: str, seconds: float, cpu_seconds: float = 0.0) -> None:
        """Add ``seconds`` [s] of wall clock, of which ``cpu_seconds`` [s] on the CPU, to ``phase``."""
        if phase not in self.seconds:
            raise ValueError(f"StepProfile: unknown phase {phase!r}, expected one of {self.PHASES}")
        self.seconds[phase] += max(0.0, seconds)
        self.cpu_seconds[phase] += max(0.0, cpu_seconds)

    def restart(self) -> None:
        """Start timing from now (the next lap measures from here)."""
        self._mark = time.perf_counter()
        self._mark_cpu = time.thread_time()

    def lap(self, phase: str) -> None:
        """Charge the time since the last lap (or restart) to ``phase``."""
        now = time.perf_counter()
        cpu = time.thread_time()
        self.add(phase, now - self._mark, cpu - self._mark_cpu)
        self._mark = now
        self._mark_cpu = cpu

    def summary(self) -> str:
        """One line: mean milliseconds per step of each phase (and its CPU part) and the sums."""
        steps = max(self.steps, 1)
        parts = [f"{name} {_MS_PER_S * self.seconds[name] / steps:.2f}" for name in self.PHASES]
        cpu = [f"{name} {_MS_PER_S * self.cpu_seconds[name] / steps:.2f}" for name in self.PHASES]
        total = _MS_PER_S * sum(self.seconds.values()) / steps
        total_cpu = _MS_PER_S * sum(self.cpu_seconds.values()) / steps
        return (f"profile, ms per step over {self.steps} steps: {', '.join(parts)} (sum {total:.2f}); "
                f"node thread CPU: {', '.join(cpu)} (sum {total_cpu:.2f})")


class WorldHost:
    """The world's side of the topic contract over ``world`` (module docstring).

    Args:
        world: the world model (pybullet, kinematic, or another implementation).
        port: the transport (publishing, graph queries, logging).
        lockstep: wait for every goal and the recorder (True) or run free (False).
        need_recorder: lockstep also waits for the recorder's acknowledgements, and start-up for its
            ready message.
        step_timeout: [s] a drone whose goal is this late keeps its last goal and is silent.
        start_timeout: [s] give up (exit code 1) when not everybody is ready by then.
        extra_ready: further names whose ready message the start waits for (``StepAck.node``).
        start_lead: [s] once everybody is ready, step 0 comes this much later, announced at once through
            ``announce_start`` (drones flown elsewhere time their rolling start to it); 0: at once.
        announce_start: called with ``start_lead`` when the start is decided.
        on_step: called with the step index when a step begins, before the world senses it (a node whose
            drones are flown elsewhere publishes the clock there, so that the vehicles' own drivers read
            their sensors at the moment the world does).
        unmatched: what else the start waits for, e.g. the readers of the world's own topics that its writers have
            not matched yet (the node's; names like "2 matched subscribers of /fc1/odom"); None: nothing.
        clock: monotonic seconds (injectable for tests).
        wait_clock: the clock ``step_timeout`` is measured on (default ``clock``; the nodes give a
            :class:`~flycam_agent.common.wait_clock.WaitClock`, so that a stall of the world's process or of
            the machine is not taken for a drone that stopped answering).
    """

    def __init__(
        self,
        world: WorldModel,
        port: WorldPort,
        *,
        lockstep: bool,
        need_recorder: bool,
        step_timeout: float,
        start_timeout: float,
        extra_ready: Iterable[str] = (),
        start_lead: float = 0.0,
        announce_start: Callable[[float], None] | None = None,
        on_step: Callable[[int], None] | None = None,
        unmatched: Callable[[], list[str]] | None = None,
        clock: Callable[[], float] = time.monotonic,
        wait_clock: WaitClock | None = None,
    ) -> None:
        self.world = world
        self.port = port
        self.lockstep = lockstep
        self.need_recorder = need_recorder
        self.step_timeout = step_timeout
        self.start_timeout = start_timeout
        self.extra_ready = frozenset(extra_ready)
        self.on_step = on_step
        self.unmatched = unmatched
        self.start_lead = start_lead
        self.announce_start = announce_start
        self.start_at: float | None = None  # clock time of step 0, once decided (with a start lead)
        self.clock = clock
        self.wait_clock: Callable[[], float] = clock if wait_clock is None else wait_clock
        self.stall_clock = wait_clock  # its stall counts go into the last line
        self.ids: tuple[int, ...] = tuple(world.agent_ids)
        self.goals: dict[int, dict[int, DroneGoal]] = {}
        self.acked: set[int] = set()
        self.ready: set[str] = set()
        self.silent: set[int] = set()  # drones that missed step_timeout; not waited for until heard again
        self.running = False
        self.finished = False
        self.exit_code = EXIT_OK
        self.timeouts = 0
        self.rejected = 0
        #: free-running: step -> drones whose goal of that step was not in when it was flown
        self.late_goals: dict[int, tuple[int, ...]] = {}
        self.late_arrivals = 0  # free-running: goals that came after their step was flown
        self._late_goal: dict[int, tuple[int, DroneGoal]] = {}  # free-running: freshest late goal per drone
        self.wait_started = clock()
        self.started = 0.0
        self.step_started = 0.0
        self.published = -1  # last step published; lockstep: world.step == published (waiting for goals)
        # or published + 1 (flown, waiting for the recorder's ack of `published`)
        self.profile = StepProfile()

    # ------------------------------------------------------------------ start-up
    def expected_ready(self) -> set[str]:
        """The names whose ready message the start waits for."""
        names = {ready_name(i) for i in self.ids} | self.extra_ready
        if self.need_recorder:
            names.add(RECORDER_NODE)
        return names

    def on_ready(self, name: str) -> None:
        """A process said it is ready (``StepAck.node`` on /flycam/ready)."""
        self.ready.add(name)

    def missing(self) -> list[str]:
        """What the start still waits for (sorted)."""
        missing = self.expected_ready() - self.ready
        if not self.world.render_ready():
            missing.add("render workers")
        if self.unmatched is not None:
            missing.update(self.unmatched())
        return sorted(missing)

    def check_start(self) -> bool:
        """Start-up poll: start once everybody is ready (True when it started now); refuse duplicates, time out."""
        if self.running or self.finished:
            return False
        duplicates = [i for i in self.ids if self.port.goal_publishers(i) > 1]
        if duplicates:
            self.port.log("error", f"duplicate agent ids {duplicates}: more than one process publishes the goal of "
                                   f"drones {duplicates}; refusing to start")
            self.finish(EXIT_FAILED_START)
            return False
        if self.clock() - self.wait_started < DISCOVERY_SETTLE_S:
            return False
        missing = [] if self.start_at is not None else self.missing()
        if not missing and self.start_lead > 0.0 and self.start_at is None:
            self.start_at = self.clock() + self.start_lead
            self.port.log("info", f"all {len(self.ready)} processes ready after "
                                  f"{self.clock() - self.wait_started:.2f} s: step 0 in {self.start_lead:.2f} s")
            if self.announce_start is not None:
                self.announce_start(self.start_lead)
            return False
        if self.start_at is not None and self.clock() < self.start_at:
            return False
        if not missing:
            self.running = True
            self.started = self.clock()
            self.port.log("info", f"all {len(self.ready)} processes ready after "
                                  f"{self.started - self.wait_started:.2f} s: starting")
            self.profile.restart()
            self.publish_step()
            return True
        if self.clock() - self.wait_started > self.start_timeout:
            self.port.log("error", f"not ready after {self.start_timeout:.0f} s: missing {missing}")
            self.finish(EXIT_FAILED_START)
        return False

    # ------------------------------------------------------------------ inputs
    def on_goal(self, topic_agent: int, sender: int, step: int, position: FloatArray, velocity: FloatArray,
                heading: FloatArray) -> bool:
        """A goal arrived on drone ``topic_agent``'s topic, sent by ``sender`` for ``step``; False if not taken.

        Vectors as in :class:`DroneGoal` (odometry frame, ENU axes); a bad goal is logged and counted.
        Free-running, a good goal of a step already flown is late: counted (:attr:`late_arrivals`), not
        logged, and flown at the next step if nothing fresher comes.
        """
        what = f"goal of drone {topic_agent} step {step}"
        try:
            if sender != topic_agent:
                raise ValueError(f"sent on drone {topic_agent}'s topic by drone {sender}")
            goal = DroneGoal(position=position, velocity=velocity, heading=heading)
            if not self.lockstep and 0 <= step < self.world.step:
                self.late_arrivals += 1  # free-running: its step is flown; the freshest goal counts
                if step > self._late_goal.get(topic_agent, (-1, goal))[0]:
                    self._late_goal[topic_agent] = (step, goal)
                return False
            if step < self.world.step or step > self.world.step + 1:
                raise ValueError(f"step {step} while the world is at step {self.world.step}")
        except ValueError as err:
            self.reject(what, err)
            return False
        if topic_agent in self.silent:
            self.silent.discard(topic_agent)
            self.port.log("info", f"drone {topic_agent} is heard again (goal of step {step}): waiting for it")
        self.goals.setdefault(step, {})[topic_agent] = goal
        self.advance()
        return True

    def reject(self, what: str, err: Exception) -> None:
        """Count and log a rejected input (the node's own conversion errors come here too)."""
        self.rejected += 1
        self.port.log("error", f"rejected {what}: {err}")

    def on_ack(self, node: str, step: int) -> None:
        """``/flycam/step_ack``: the recorder holds every message of ``step``."""
        if node == RECORDER_NODE:
            self.acked.add(step)
            self.advance()

    # ------------------------------------------------------------------ stepping
    def goals_complete(self, step: int) -> bool:
        """Every drone that is not silent has sent its goal of ``step``."""
        got = self.goals.get(step, {})
        return all(i in got for i in self.ids if i not in self.silent)

    def _ack_in(self, step: int) -> bool:
        return not self.need_recorder or step in self.acked

    def advance(self) -> None:
        """Lockstep: fly step k once its goals are in; publish step k+1 once the recorder holds step k."""
        if not (self.running and self.lockstep) or self.finished:
            return
        k = self.published
        if self.world.step == k:
            if not self.goals_complete(k):
                return
            self.profile.lap("agents")
            self._fly()
        if self.world.step == k + 1 and self._ack_in(k):
            self.profile.lap("recorder")
            self._next_step()

    def check_timeout(self) -> None:
        """Lockstep poll: a drone silent for step_timeout keeps its last goal; a late recorder is not waited for.

        Duplicate agent ids are checked at start only: the endpoints of a killed agent stay in the DDS
        graph for its lease duration, so mid-run a restarted agent would look like a duplicate."""
        waited = self.wait_clock() - self.step_started  # read at every poll: a WaitClock sees stalls between reads
        if not (self.running and self.lockstep) or self.finished:
            return
        if waited < self.step_timeout:
            return
        k = self.published
        got = self.goals.get(k, {})
        missing = sorted(i for i in self.ids if i not in got and i not in self.silent) if self.world.step == k else []
        recorder_late = not self._ack_in(k)
        self.timeouts += 1
        self.silent.update(missing)
        self.port.log("warning",
                      f"step {k}: waited {waited:.1f} s; no goal from drones {missing}"
                      f"{' and no recorder ack' if recorder_late else ''}: they keep their last goals"
                      f"{' and are not waited for until heard again' if missing else ''}")
        if self.world.step == k:
            self.profile.lap("agents")
            self._fly()
        self.profile.lap("recorder")
        self._next_step()

    def free_tick(self) -> None:
        """Free-running: fly the current step with whatever goals are in, publish the next."""
        if self.running and not self.finished:
            self.profile.lap("agents")
            self._fly()
            self._next_step()

    def _fly(self) -> None:
        k = self.world.step
        goals = self.goals.pop(k, {})
        goal_steps: dict[int, int] = {}
        if not self.lockstep:
            late = tuple(i for i in self.ids if i not in goals)
            if late:
                self.late_goals[k] = late
            for i in late:  # the freshest late goal (the world keeps its own goal if that is newer)
                if i in self._late_goal:
                    goal_steps[i], goals[i] = self._late_goal[i]
            self._late_goal.clear()
        self.world.apply(goals, goal_steps=goal_steps or None)
        for old in [s for s in self.goals if s < k]:
            del self.goals[old]
        self.profile.steps += 1
        self.profile.lap("fly")

    def _stalls(self) -> str:
        """", k stalls of the world's process (longest X s)" when its WaitClock saw any."""
        clock = self.stall_clock
        return f", {clock.stalls} stalls (longest {clock.longest_stall:.1f} s)" if clock and clock.stalls else ""

    def _next_step(self) -> None:
        """After flying step k: publish step k+1, or end the run."""
        self.acked.discard(self.published)
        if self.world.done:
            wall = self.clock() - self.started
            steps = self.world.total_steps
            dk = self.world.config.control_period
            self.port.log("info",
                          f"run complete: {steps} steps in {wall:.2f} s ({steps / max(wall, 1e-9):.1f} steps/s, "
                          f"{steps * dk / max(wall, 1e-9):.2f}x real time), {self.timeouts} step timeouts, "
                          f"{self.rejected} rejected messages{self._stalls()}")
            if not self.lockstep:
                self.port.log("info", self.late_summary())
            self.port.log("info", self.profile.summary())
            self.finish(EXIT_OK)
            return
        self.publish_step()

    def publish_step(self) -> None:
        """Publish the current step: clock, small messages and ground truth, then each image as it is ready."""
        if self.on_step is not None:
            self.on_step(self.world.step)
        observation = self.world.sense(images=False)
        self.published = observation.step
        self.profile.lap("sense")
        self.port.publish_observation(observation)
        self.profile.lap("publish")
        if self.world.config.camera_mode == "rendered":
            for agent_id, image in self._images():
                self.profile.lap("images")
                self.port.publish_image(observation.step, agent_id, image)
                self.profile.lap("publish")
        self.step_started = self.wait_clock()

    def _images(self) -> Iterable[tuple[int, NDArray[np.uint8]]]:
        return self.world.images_as_ready()

    def late_summary(self) -> str:
        """Free-running: one line on the late goals of the run (steps, drone-steps, per drone, which steps)."""
        flown = self.profile.steps
        drone_steps = sum(len(late) for late in self.late_goals.values())
        per_drone = {i: sum(i in late for late in self.late_goals.values()) for i in self.ids}
        return (f"free-running: late goals at {len(self.late_goals)} of {flown} steps, {drone_steps} of "
                f"{flown * len(self.ids)} drone-steps ({self.late_arrivals} arrived after their step); per drone "
                f"{', '.join(f'{i}: {c}' for i, c in per_drone.items())}; steps {_ranges(sorted(self.late_goals))}")

    def finish(self, code: int) -> None:
        """End the run with exit code ``code`` (the node stops spinning)."""
        self.finished = True
        self.exit_code = code


def _ranges(steps: list[int]) -> str:
    """Sorted step indices as ranges: [0, 1, 2, 7, 9, 10] -> "0-2, 7, 9-10" ("none" when empty)."""
    if not steps:
        return "none"
    parts: list[str] = []
    start = previous = steps[0]
    for step in [*steps[1:], None]:
        if step is not None and step == previous + 1:
            previous = step
            continue
        parts.append(f"{start}" if start == previous else f"{start}-{previous}")
        if step is not None:
            start = previous = step
    return ", ".join(parts)
