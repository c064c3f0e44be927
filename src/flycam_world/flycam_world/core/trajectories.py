"""Target trajectories LT, ST, T1, T2 (SPEC 6, paper Fig. 3): builders, CSV files, loader, plot.

Files ``flycam_world/trajectories/{LT,ST,T1,T2}.csv`` hold one row per control step
k = 0..steps (steps + 1 rows) with the columns

    t [s], x [m], y [m], vx [m/s], vy [m/s]

in the world frame (ENU), the target starting at the origin. t = k * 0.04 s.

- LT: constant velocity (3, 0) m/s, 8 s (200 steps).
- ST: velocity (2, 2 cos(0.4 pi t)) m/s, 8 s; position (2 t, (5/pi) sin(0.4 pi t)) exactly.
- T1, T2: hand-drawn in the paper and not published; rebuilt by :func:`build_reconstructed`
  (seeded, see docs/TRAJECTORIES.md): a smooth heading profile (tanh turns, plus filtered
  noise for T2) and a speed profile are integrated, and the path is then rotated and scaled
  so that its displacement / duration is exactly the paper's average velocity.

Rebuild the CSVs with ``python -m flycam_tools.trajectories --rebuild`` and the figure
with ``--plot`` (run from the repository root, or pass ``--figure-dir``).

:func:`load_trajectory` validates a file (exists, columns, finite, t strictly increasing from
0 with uniform 0.04 s spacing, at least 2 rows, starts at the origin) and raises
``ValueError`` with a one-line message naming the file and the problem. Files with another
spacing are rejected, not resampled: the world advances one row per control step.
"""

from __future__ import annotations

import csv
import importlib.resources
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flycam_agent.common.geometry import FloatArray
from flycam_world.core.generated import GENERATED_PATHS, build_generated
from flycam_world.core.trajectory_base import CONTROL_PERIOD_S, Trajectory, filtered_noise

__all__ = [
    "CONTROL_PERIOD_S",
    "CSV_COLUMNS",
    "KNOWN_TRAJECTORIES",
    "TRAJECTORY_SPECS",
    "Trajectory",
    "TrajectorySpec",
    "build_linear",
    "build_reconstructed",
    "build_sinusoidal",
    "build_trajectory",
    "filtered_noise",
    "heading_deviation_deg",
    "load_trajectory",
    "run_length",
    "trajectory_path",
    "write_trajectory_csv",
]

#: required CSV columns, in file order
CSV_COLUMNS = ("t", "x", "y", "vx", "vy")
KNOWN_TRAJECTORIES = ("LT", "ST", "T1", "T2")
#: tolerance [s] on t(0) = 0 and on the spacing of t
TIME_TOLERANCE_S = 1e-6
#: tolerance [m] on the start at the origin
START_TOLERANCE_M = 1e-6
#: seed of the T1/T2 reconstruction
RECONSTRUCTION_SEED = 20170529
#: decimals written to the CSV files (1 um, 1 um/s)
CSV_DECIMALS = 6
_PACKAGE = "flycam_world"
_DATA_DIR = "trajectories"

# LT, ST (SPEC 1, 6)
LT_VELOCITY_M_S = (3.0, 0.0)
ST_FORWARD_SPEED_M_S = 2.0
ST_LATERAL_AMPLITUDE_M_S = 2.0
ST_ANGULAR_FREQUENCY_RAD_S = 0.4 * math.pi


@dataclass(frozen=True)
class TrajectorySpec:
    """Duration and average velocity of a paper trajectory (SPEC 1, 6).

    Attributes:
        steps: number of control steps (the file has steps + 1 rows).
        average_velocity: displacement / duration [m/s], world xy.
    """

    steps: int
    average_velocity: tuple[float, float]

    @property
    def duration(self) -> float:
        """steps * dk [s]."""
        return self.steps * CONTROL_PERIOD_S


TRAJECTORY_SPECS: dict[str, TrajectorySpec] = {
    "LT": TrajectorySpec(200, (3.0, 0.0)),
    "ST": TrajectorySpec(200, (2.0, 0.0)),
    "T1": TrajectorySpec(2000, (2.5, -0.24)),
    "T2": TrajectorySpec(4666, (2.15, 0.06)),
}


def heading_deviation_deg(trajectory: Trajectory) -> FloatArray:
    """Heading of the velocity relative to the start heading [deg], wrapped to (-180, 180], shape (n,)."""
    heading = np.arctan2(trajectory.velocity[:, 1], trajectory.velocity[:, 0])
    rel = np.angle(np.exp(1j * (heading - heading[0])))
    return np.asarray(np.degrees(rel), dtype=float)


def _times(steps: int) -> FloatArray:
    return np.arange(steps + 1, dtype=float) * CONTROL_PERIOD_S


def _with_height(name: str, t: FloatArray, xy: FloatArray, vxy: FloatArray, height: float) -> Trajectory:
    n = t.shape[0]
    position = np.column_stack([xy, np.full(n, float(height))])
    velocity = np.column_stack([vxy, np.zeros(n)])
    return Trajectory(name=name, t=t, position=position, velocity=velocity)


def build_linear(height: float = 0.0) -> Trajectory:
    """LT: constant velocity (3, 0) m/s for 8 s (200 steps), from the origin."""
    t = _times(TRAJECTORY_SPECS["LT"].steps)
    v = np.tile(np.asarray(LT_VELOCITY_M_S), (t.shape[0], 1))
    return _with_height("LT", t, v * t[:, None], v, height)


def build_sinusoidal(height: float = 0.0) -> Trajectory:
    """ST: velocity (2, 2 cos(0.4 pi t)) m/s for 8 s, position (2 t, (5/pi) sin(0.4 pi t))."""
    t = _times(TRAJECTORY_SPECS["ST"].steps)
    w = ST_ANGULAR_FREQUENCY_RAD_S
    vxy = np.column_stack([np.full_like(t, ST_FORWARD_SPEED_M_S), ST_LATERAL_AMPLITUDE_M_S * np.cos(w * t)])
    xy = np.column_stack([ST_FORWARD_SPEED_M_S * t, ST_LATERAL_AMPLITUDE_M_S / w * np.sin(w * t)])
    return _with_height("ST", t, xy, vxy, height)


@dataclass(frozen=True)
class _Turn:
    """A smooth heading change: ``delta_deg * (1 + tanh((t - centre_s) / width_s)) / 2``."""

    centre_s: float
    width_s: float
    delta_deg: float


@dataclass(frozen=True)
class _Design:
    turns: tuple[_Turn, ...]
    speed_wave_amplitude: float  # relative speed variation
    speed_wave_period_s: float
    heading_noise_std_deg: float  # std of the filtered heading noise
    speed_noise_std: float  # std of the filtered relative speed noise
    noise_filter_s: float  # std of the Gaussian smoothing kernel of the noise [s]


# Turn times and sizes follow the paper's description (Sec. VI, Fig. 3, Fig. 4): T1 has two
# clear turns before step 1000 (t < 40 s) and then a gentle drift; T2 is longer, noisier, with
# a curve after step 1500 (t > 60 s) and one before step 3000 (t < 120 s).
_DESIGNS: dict[str, _Design] = {
    "T1": _Design(
        turns=(_Turn(10.0, 2.0, 70.0), _Turn(25.0, 2.5, -115.0), _Turn(55.0, 8.0, 55.0)),
        speed_wave_amplitude=0.08,
        speed_wave_period_s=37.0,
        heading_noise_std_deg=0.0,
        speed_noise_std=0.0,
        noise_filter_s=1.0,
    ),
    "T2": _Design(
        turns=(_Turn(72.0, 4.0, 55.0), _Turn(110.0, 4.0, -95.0), _Turn(150.0, 10.0, 40.0)),
        speed_wave_amplitude=0.06,
        speed_wave_period_s=53.0,
        heading_noise_std_deg=7.0,
        speed_noise_std=0.08,
        noise_filter_s=0.6,
    ),
}


def build_reconstructed(name: str, height: float = 0.0, seed: int = RECONSTRUCTION_SEED) -> Trajectory:
    """T1 or T2 rebuilt from the paper's description (SPEC 6), deterministic for a seed.

    A heading profile (relative to the start: sum of tanh turns, plus for T2 Gaussian noise
    smoothed over ``noise_filter_s``) and a relative speed profile (slow sine wave, plus
    smoothed noise for T2) are integrated with the trapezoid rule. The path is then rotated
    and scaled in the xy plane so that its displacement / duration equals the paper's average
    velocity exactly (rotation keeps the relative headings and the shape).
    """
    if name not in _DESIGNS:
        raise ValueError(f"build_reconstructed: {name!r} is not one of {tuple(_DESIGNS)}")
    design = _DESIGNS[name]
    spec = TRAJECTORY_SPECS[name]
    t = _times(spec.steps)
    n = t.shape[0]
    rng = np.random.default_rng([seed, KNOWN_TRAJECTORIES.index(name)])
    kernel_steps = design.noise_filter_s / CONTROL_PERIOD_S
    heading_deg = np.zeros(n)
    for turn in design.turns:
        heading_deg += turn.delta_deg * 0.5 * (1.0 + np.tanh((t - turn.centre_s) / turn.width_s))
    heading_noise = filtered_noise(rng, n, kernel_steps)
    speed_noise = filtered_noise(rng, n, kernel_steps)
    heading_deg += design.heading_noise_std_deg * heading_noise
    heading_deg -= heading_deg[0]
    speed = 1.0 + design.speed_wave_amplitude * np.sin(2.0 * math.pi * t / design.speed_wave_period_s)
    speed += design.speed_noise_std * speed_noise
    heading = np.radians(heading_deg)
    vxy = speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
    steps_xy = 0.5 * (vxy[1:] + vxy[:-1]) * CONTROL_PERIOD_S
    xy = np.vstack([np.zeros((1, 2)), np.cumsum(steps_xy, axis=0)])
    target = np.asarray(spec.average_velocity, dtype=float) * spec.duration
    got = xy[-1]
    angle = math.atan2(target[1], target[0]) - math.atan2(got[1], got[0])
    scale = float(np.linalg.norm(target) / np.linalg.norm(got))
    c, s = math.cos(angle), math.sin(angle)
    transform = scale * np.array([[c, -s], [s, c]])
    return _with_height(name, t, xy @ transform.T, vxy @ transform.T, height)


def build_trajectory(name: str, height: float = 0.0) -> Trajectory:
    """Build LT, ST, T1 or T2 from its definition (no file)."""
    if name == "LT":
        return build_linear(height)
    if name == "ST":
        return build_sinusoidal(height)
    if name in ("T1", "T2"):
        return build_reconstructed(name, height)
    raise ValueError(f"unknown trajectory {name!r}; known trajectories: {', '.join(KNOWN_TRAJECTORIES)}")


def trajectory_path(name: str) -> Path:
    """Path of the shipped CSV file of a known trajectory."""
    if name not in KNOWN_TRAJECTORIES:
        raise ValueError(f"unknown trajectory {name!r}; known trajectories: {', '.join(KNOWN_TRAJECTORIES)}")
    return Path(str(importlib.resources.files(_PACKAGE).joinpath(f"{_DATA_DIR}/{name}.csv")))


def write_trajectory_csv(trajectory: Trajectory, path: Path) -> None:
    """Write a trajectory as CSV (columns t, x, y, vx, vy; :data:`CSV_DECIMALS` decimals)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data = np.column_stack(
        [trajectory.t, trajectory.position[:, 0], trajectory.position[:, 1], trajectory.velocity[:, :2]]
    )
    fmt = f"%.{CSV_DECIMALS}f"
    with path.open("w", newline="") as handle:
        handle.write(",".join(CSV_COLUMNS) + "\n")
        for row in data:
            handle.write(",".join(fmt % value for value in row) + "\n")


def _read_columns(path: Path) -> dict[str, FloatArray]:
    try:
        handle = path.open(newline="")
    except OSError as err:
        raise ValueError(f"trajectory file {path}: cannot be read ({err.strerror})") from err
    with handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None:
            raise ValueError(f"trajectory file {path}: empty file, expected a header {','.join(CSV_COLUMNS)}")
        names = [h.strip() for h in header]
        missing = [c for c in CSV_COLUMNS if c not in names]
        if missing:
            raise ValueError(
                f"trajectory file {path}: missing column(s) {', '.join(missing)} (header: {','.join(names)})"
            )
        index = {c: names.index(c) for c in CSV_COLUMNS}
        values: dict[str, list[float]] = {c: [] for c in CSV_COLUMNS}
        for row_number, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            for column, i in index.items():
                if i >= len(row):
                    raise ValueError(f"trajectory file {path}: line {row_number} has no value for column {column}")
                try:
                    value = float(row[i])
                except ValueError as err:
                    raise ValueError(
                        f"trajectory file {path}: line {row_number}, column {column}: {row[i]!r} is not a number"
                    ) from err
                if not math.isfinite(value):
                    raise ValueError(
                        f"trajectory file {path}: line {row_number}, column {column}: non-finite value {row[i]!r}"
                    )
                values[column].append(value)
    return {c: np.asarray(v, dtype=float) for c, v in values.items()}


def _validate_time(path: Path, t: FloatArray) -> None:
    if t.shape[0] < 2:
        raise ValueError(f"trajectory file {path}: needs at least 2 rows, got {t.shape[0]}")
    if abs(t[0]) > TIME_TOLERANCE_S:
        raise ValueError(f"trajectory file {path}: t must start at 0 s, got {t[0]}")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"trajectory file {path}: t must be strictly increasing, got {t[i + 1]} after {t[i]} (data row {i + 2})"
        )
    off = np.flatnonzero(np.abs(dt - CONTROL_PERIOD_S) > TIME_TOLERANCE_S)
    if off.size:
        i = int(off[0])
        raise ValueError(
            f"trajectory file {path}: t spacing must be uniform {CONTROL_PERIOD_S} s (one row per control step), "
            f"got {dt[i]:.6g} s between data rows {i + 1} and {i + 2}"
        )


def load_trajectory(name_or_path: str | Path, height: float = 0.0) -> Trajectory:
    """Load a known trajectory ("LT", "ST", "T1", "T2"), a generated path (core/generated.py) or a CSV file.

    Args:
        name_or_path: a known name, or the path of a CSV file (a ``Path``, or a string that
            ends in ``.csv`` or contains a path separator).
        height: z [m] given to every position (the target centre's height above the ground).

    Raises ``ValueError`` for an unknown name (listing the known ones) or a bad file (one line
    naming the file and the problem). The returned times are exactly ``k * 0.04`` s.
    """
    if not math.isfinite(height):
        raise ValueError(f"load_trajectory: height must be finite, got {height!r}")
    if isinstance(name_or_path, Path):
        path, name = name_or_path, name_or_path.stem
    elif name_or_path in GENERATED_PATHS:
        return build_generated(name_or_path, height)
    elif name_or_path in KNOWN_TRAJECTORIES:
        path, name = trajectory_path(name_or_path), name_or_path
    elif name_or_path.lower().endswith(".csv") or "/" in name_or_path or "\\" in name_or_path:
        path, name = Path(name_or_path), Path(name_or_path).stem
    else:
        raise ValueError(
            f"unknown trajectory {name_or_path!r}; known trajectories: {', '.join(KNOWN_TRAJECTORIES)}, "
            f"generated: {', '.join(GENERATED_PATHS)} (or give the path of a .csv file)"
        )
    if not path.is_file():
        raise ValueError(f"trajectory file {path}: does not exist")
    columns = _read_columns(path)
    _validate_time(path, columns["t"])
    start = np.array([columns["x"][0], columns["y"][0]])
    if np.max(np.abs(start)) > START_TOLERANCE_M:
        raise ValueError(f"trajectory file {path}: the target must start at the origin, got (x, y) = {tuple(start)}")
    t = _times(columns["t"].shape[0] - 1)
    xy = np.column_stack([columns["x"], columns["y"]])
    vxy = np.column_stack([columns["vx"], columns["vy"]])
    return _with_height(name, t, xy, vxy, height)


def run_length(trajectory: str | Path, steps: int) -> int:
    """K, the steps of a run: ``steps`` when it is > 0 (the scenario's ``steps``), else the whole trajectory."""
    return steps if steps > 0 else load_trajectory(trajectory).steps
