"""Scenario files: one ROS 2 params YAML per run, read by every flycam process.

A scenario file holds the shared values under ``/**: ros__parameters:`` so that the world node,
every agent node, the recorder and the single-process reference loop read the same file::

    /**:
      ros__parameters:
        n_cameras: 6
        trajectory: LT
        alpha: 0.05

Every key is a field of :class:`Scenario` (flat, primitive values, SI units). Unknown keys
(typos), wrong types and out-of-range values are rejected with :class:`ScenarioError`, one line
naming the key, the value and the file. The agent's share of the values becomes an
:class:`~flycam_agent.core.agent.AgentConfig` through :func:`agent_config`; the world builds its
own configuration from the same :class:`Scenario`.

Pure Python: no rclpy.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import pathlib
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any

import yaml

from flycam_agent.common.params import BOUNDS, altitude_problem, gain_alpha_max_problem, neighbours_problem, problem

__all__ = [
    "FIELD_TYPES",
    "PRESETS",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "parse_assignment",
    "preset_path",
    "scenario_to_yaml",
]

PRESETS = ("lt", "st", "t1", "t2")


class ScenarioError(ValueError):
    """A scenario file or value is invalid; the message is one line naming the problem.

    ``key`` is the scenario key the problem is about, when there is one (so that a caller can
    name where that value came from: the file, or an option typed on the command line).
    """

    def __init__(self, message: str, *, key: str | None = None) -> None:
        super().__init__(message)
        self.key = key


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Every parameter of a flycam run (SPEC defaults). Units in brackets.

    Attributes:
        n_cameras: number of flying cameras N (>= 3; the paper uses 6, 8, 10, 12).
        trajectory: target trajectory: LT, ST, T1, T2 or a path to a trajectory CSV.
        formation_radius: L of Eq. 11 [m], > 0.
        altitude: A of Eq. 11 [m], > 0.
        start_speed: initial camera speed along +x [m/s] (SPEC 1: "2 dk" reads 2 m/s).
        alpha: thrust amplification of Eq. 4 [m/s per step], >= 0.
        tau_a: history of Eq. 3 [steps], >= 1.
        epsilon: separation tolerance of Eq. 8 [m], >= 0.
        sigma_m: Sigma_m = diag(sigma_m, sigma_m) of Eq. 1 [px^2], > 0.
        noise_pn: detection noise p_n (sigma = p_n * W px), in [0, 1].
        miss_pm: missed-detection probability p_m per frame, in [0, 1].
        seed: seed of every random draw of the run (noise models), >= 0.
        camera_mode: "rendered" (pybullet TinyRenderer + OpenCV detector) or "projection"
            (exact pinhole projection of the target centre, no rendering).
        heading_mode: "goal" (the paper's Eq. 10), "velocity" or "hold" (SPEC 4).
        camera_mount: how the camera is held (SPEC 2): "locked" (a stabilised gimbal holding the
            camera at its k = 0 world attitude R_i(0) R_c: the paper's setting), "follow" (roll
            and pitch stabilised, yaw with the body) or "rigid" (fixed to the body).
        image_size: image side W = H [px], > 0.
        angle_of_view: full angle of view phi [rad], in (0, pi).
        control_period: dk [s], > 0.
        physics_substeps: physics/controller sub-steps per control step, >= 1.
        neighbours: ring neighbours per agent (even, >= 2; the circle rule uses two).
        proximity_noise: std of the proximity sensor's relative positions [m], >= 0.
        odometry_drift: std of the odometry random walk [m/sqrt(s)], >= 0.
        target_size: side of the cubic target [m], > 0.
        steps: steps to run; 0 runs the whole trajectory.
        hold_altitude: goals keep the take-off altitude (paper Sec. III: one altitude for all).
        lockstep: distributed runs: the world waits for every goal and the recorder each step.
        step_timeout: lockstep: seconds the world waits for a missing goal before it lets that
            drone keep its last goal, > 0 (on a WaitClock: a stall of the world's process or of the
            machine is not counted, flycam_agent/common/wait_clock.py).
        share_timeout: seconds an agent waits for a neighbour's velocity share before it goes on
            without that neighbour (until it is heard again), > 0 (on a WaitClock too).
        share_loss: fault injection: probability that a neighbour's velocity share is lost on its
            way to an agent, in [0, 1] (flycam_agent/core/faults.py).
        image_loss: fault injection: probability that a camera image is lost, in [0, 1].
        takeoff_yaw: body heading at k = 0: "velocity" (along the start velocity; what Eq. 10
            commands at k = 0) or "target" (facing the formation centre). docs/DESIGN.md.
        gain_schedule: beyond the paper, "off" or "drift" (multi-phase mapping M,
            flycam_agent/core/extensions.py, docs/EXPERIMENTS.md).
        gain_alpha_max: largest scheduled gain of "drift" [m/s per step], >= alpha.
        gain_drift_steps: far-off-centre detections in a row that start the drift phase, >= 1.
        lost_strategy: beyond the paper, "off" or "last_direction" (lost-target memory).
        lost_push_steps: steps after a loss during which "last_direction" pushes, >= 1.
        blackout_start: first step of a forced loss of detections, >= 0.
        blackout_steps: length of the forced loss [steps], >= 0 (0 = none).
        blackout_agents: agents 1..M whose detections are forced lost; 0 = every agent.
        tracking: "paper" (Eq. 1-5 as published) or "robust" (beyond the paper: the paper's
            law plus one fixed set of extensions, flycam_agent/core/robust.py, docs/EXPERIMENTS.md).
    """

    n_cameras: int = 6
    trajectory: str = "LT"
    formation_radius: float = 15.0
    altitude: float = 10.0
    start_speed: float = 2.0
    alpha: float = 0.05
    tau_a: int = 4
    epsilon: float = 0.1
    sigma_m: float = 50.0
    noise_pn: float = 0.0
    miss_pm: float = 0.0
    seed: int = 0
    camera_mode: str = "rendered"
    heading_mode: str = "goal"
    camera_mount: str = "locked"
    image_size: int = 100
    angle_of_view: float = math.pi / 5.0
    control_period: float = 0.04
    physics_substeps: int = 10
    neighbours: int = 2
    proximity_noise: float = 0.0
    odometry_drift: float = 0.0
    target_size: float = 1.0
    steps: int = 0
    hold_altitude: bool = True
    lockstep: bool = True
    step_timeout: float = 5.0
    share_timeout: float = 1.0
    share_loss: float = 0.0
    image_loss: float = 0.0
    takeoff_yaw: str = "velocity"
    gain_schedule: str = "off"
    gain_alpha_max: float = 0.2
    gain_drift_steps: int = 5
    lost_strategy: str = "off"
    lost_push_steps: int = 50
    blackout_start: int = 0
    blackout_steps: int = 0
    blackout_agents: int = 0
    tracking: str = "paper"

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            _check_type(field.name, value, FIELD_TYPES[field.name])
        for name in BOUNDS:  # the shared table of allowed values (params.py)
            text = problem(name, getattr(self, name))
            _require(text is None, name, getattr(self, name), text or "")
        _require(bool(self.trajectory.strip()), "trajectory", self.trajectory, "must not be empty")
        for name, text in (("neighbours", neighbours_problem(self.neighbours, self.n_cameras)),
                           ("gain_alpha_max", gain_alpha_max_problem(self.gain_alpha_max, self.alpha)),
                           ("altitude", altitude_problem(self.altitude, self.target_size))):
            _require(text is None, name, getattr(self, name), text or "")

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some values changed (validated like a file)."""
        return from_mapping({**self.as_dict(), **changes}, source="replace()")

    def as_dict(self) -> dict[str, Any]:
        """Plain dict of every value (the resolved parameters written into summaries and bags)."""
        return dataclasses.asdict(self)


FIELD_TYPES: dict[str, type] = {
    field.name: {"int": int, "float": float, "str": str, "bool": bool}[str(field.type)]
    for field in dataclasses.fields(Scenario)
}
"""The Python type of every scenario field (int, float, str, bool), read off the dataclass: the one table of
field types (the ROS parameter declarations of :mod:`flycam_agent.ros.ros_io` use it too)."""


def _check_type(name: str, value: Any, expected: type) -> None:
    if expected is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok and not math.isfinite(float(value)):
            raise ScenarioError(f"scenario value {name}={value!r} must be a finite number", key=name)
    elif expected is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, expected)
    if not ok:
        raise ScenarioError(
            f"scenario value {name}={value!r} has type {type(value).__name__}, expected {expected.__name__}", key=name
        )


def _require(condition: bool, name: str, value: Any, message: str) -> None:
    if not condition:
        raise ScenarioError(f"scenario value {name}={value!r} {message}", key=name)


def _coerce(name: str, value: Any) -> Any:
    """Ints are accepted where floats are expected (YAML writes 15 for 15.0)."""
    if FIELD_TYPES[name] is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def from_mapping(values: Mapping[str, Any], *, source: str, origins: Mapping[str, str] | None = None) -> Scenario:
    """Build a validated :class:`Scenario` from a flat mapping; unknown keys are errors.

    Errors start with ``source`` (e.g. the file name), or, for a key listed in ``origins``, with
    where that key's value came from (e.g. ``"--n 2"``, an option typed on the command line).
    """
    where = dict(origins or {})
    known = set(FIELD_TYPES)
    for key in values:
        if key not in known:
            hint = difflib.get_close_matches(str(key), sorted(known), n=1)
            suggestion = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ScenarioError(f"{where.get(key, source)}: unknown scenario key {key!r}{suggestion}", key=key)
    try:
        return Scenario(**{key: _coerce(key, value) for key, value in values.items()})
    except ScenarioError as err:
        origin = where.get(err.key, source) if err.key is not None else source
        raise ScenarioError(f"{origin}: {err}", key=err.key) from err


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse a ``--set name=value`` override; the value is read as YAML (``alpha=0.1``, ``lockstep=false``)."""
    name, sep, raw = text.partition("=")
    if not sep or not name.strip():
        raise ScenarioError(f"--set {text}: expected name=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else raw
    except yaml.YAMLError as err:
        raise ScenarioError(f"--set {text}: value is not valid YAML") from err
    return name.strip(), value


def preset_path(name: str) -> pathlib.Path:
    """Path of a shipped scenario (``lt``, ``st``, ``t1``, ``t2``)."""
    key = name.lower().removesuffix(".yaml")
    if key not in PRESETS:
        raise ScenarioError(f"unknown scenario preset {name!r}; known: {', '.join(PRESETS)}")
    return pathlib.Path(str(resources.files("flycam_agent") / "scenarios" / f"{key}.yaml"))


def _read_file(path: pathlib.Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ScenarioError(f"cannot read scenario file {path}: {err.strerror}") from err
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ScenarioError(f"{path}: not valid YAML{where}") from err
    if not isinstance(document, dict) or "/**" not in document:
        raise ScenarioError(
            f"{path}: expected a ROS 2 params file with the shared values under '/**: ros__parameters:'"
        )
    extra = sorted(set(document) - {"/**"})
    if extra:
        raise ScenarioError(f"{path}: only the '/**' section is allowed in a scenario file, found {extra}")
    section = document["/**"]
    if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
        raise ScenarioError(f"{path}: '/**' must hold a 'ros__parameters' mapping")
    return dict(section["ros__parameters"])


def load_scenario(
    path: str | pathlib.Path | None = None,
    *,
    overrides: Mapping[str, Any] | None = None,
    assignments: Sequence[str] = (),
    override_options: Mapping[str, str] | None = None,
) -> Scenario:
    """Read a scenario file (default: the shipped LT preset), then apply overrides and ``--set`` assignments.

    ``path`` may also be a preset name (``lt``, ``st``, ``t1``, ``t2``). An error about a value of
    ``assignments`` names that assignment (``--set alpah=0.1: unknown scenario key ...``); one about
    an override names ``override_options[key]`` (the option typed, e.g. ``--n 2``) when given, else
    ``key=value``; the other errors name the file.
    """
    if path is None:
        file = preset_path("lt")
    elif isinstance(path, str) and path.lower().removesuffix(".yaml") in PRESETS and not pathlib.Path(path).exists():
        file = preset_path(path)
    else:
        file = pathlib.Path(path)
    values = _read_file(file)
    origins: dict[str, str] = {}
    for key, value in (overrides or {}).items():
        values[key] = value
        origins[key] = (override_options or {}).get(key, f"{key}={value}")
    for text in assignments:
        name, value = parse_assignment(text)
        values[name] = value
        origins[name] = f"--set {text}"
    return from_mapping(values, source=str(file), origins=origins)


def scenario_to_yaml(scenario: Scenario) -> str:
    """The resolved scenario as a params YAML file (round-trips through :func:`load_scenario`)."""
    return yaml.safe_dump({"/**": {"ros__parameters": scenario.as_dict()}}, sort_keys=False)
