"""Per-step judge measures during a run (the core of flycam-live-judge), on plain values.

:class:`LiveJudge` takes the ground truth of each step (as a one-step
:class:`~flycam_tools.metrics.GroundTruthSeries`, see :func:`ground_truth_row`) and the
cameras' detections, and hands back a :class:`StepRatio` per step:

- the view ratio r(k) (SPEC 7), computed by :func:`flycam_tools.metrics.view_ratio` on the
  one-step series, so it is the offline judge's number exactly;
- the detection ratio, by :func:`flycam_tools.metrics.detection_ratio` on a one-step
  :class:`~flycam_tools.metrics.DetectionSeries`. A camera whose detection has not arrived
  counts as not detecting (MISSING), as in the offline judge, if the judge has a detection of
  that camera for this step or an earlier one. Before a camera's first detection (a judge
  started late, or whose subscription matched late: measured up to ~50 steps behind the world
  on a loaded machine) the judge cannot tell "not connected yet" from "not reporting", and the
  step's detection ratio is NaN (unknown). The view ratio needs only the ground truth.

A step is complete when its ground truth and a detection of every camera are in. Detections
may come before or after their ground truth; a step whose detections are still missing when
the ground truth of step k + ``lag_steps`` arrives (or at :meth:`LiveJudge.flush`) is completed
with what it has. Steps are handed back in step order: a complete step waits for the
incomplete ones before it (at most ``lag_steps`` steps). Messages of completed steps, repeated
messages and detections of unknown cameras are counted and otherwise ignored.

Pure Python + numpy: no rclpy, no message types (:func:`ground_truth_row` reads the fields of
a flycam_msgs/WorldState by name, from rclpy or rosbags alike).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flycam_tools.messages import ground_truth_series
from flycam_tools.metrics import (
    DETECTED,
    DROPPED,
    MISSING,
    NOT_VISIBLE,
    DetectionSeries,
    GroundTruthSeries,
    detection_ratio,
    view_ratio,
)

__all__ = ["DEFAULT_LAG_STEPS", "LiveJudge", "LiveSummary", "StepRatio", "ground_truth_row"]

DEFAULT_LAG_STEPS = 2
"""A step with missing detections is completed when the ground truth this many steps later arrives."""


def ground_truth_row(msg: Any) -> GroundTruthSeries:
    """The one-step :class:`GroundTruthSeries` of a flycam_msgs/WorldState message (rclpy or rosbags), with the
    body attitudes, and the odometry origins when the message has one per drone (:func:`messages.ground_truth_series`).

    Raises ValueError when the arrays have different lengths or a camera quaternion is zero.
    """
    return ground_truth_series([msg])


@dataclass(frozen=True)
class StepRatio:
    """The measures of one step.

    Attributes:
        step: step number k.
        view_ratio: fraction of the N cameras whose image contains the target centre (ground truth).
        detection_ratio: fraction of the N cameras that reported DETECTED; NaN while some camera has
            not been heard from yet (module docstring).
        detections: detection messages that arrived for this step (N when complete).
        n_cameras: N.
    """

    step: int
    view_ratio: float
    detection_ratio: float
    detections: int
    n_cameras: int

    @property
    def complete(self) -> bool:
        """Every camera's detection arrived."""
        return self.detections == self.n_cameras


@dataclass(frozen=True)
class LiveSummary:
    """Mean and minimum of the ratios over the completed steps (None before the first step).

    The detection ratio's are over the ``detection_steps`` steps where it is known (not NaN).
    """

    steps: int
    view_ratio_mean: float | None
    view_ratio_min: float | None
    detection_ratio_mean: float | None
    detection_ratio_min: float | None
    incomplete_steps: int
    ignored_messages: int
    detection_steps: int = 0

    def line(self) -> str:
        """One log line: ``K steps: view ratio mean m min n, detection ratio mean ... min ...``."""
        def fmt(x: float | None) -> str:
            return "n/a" if x is None else f"{x:.4f}"
        return (
            f"{self.steps} steps: view ratio mean {fmt(self.view_ratio_mean)} min {fmt(self.view_ratio_min)}, "
            f"detection ratio mean {fmt(self.detection_ratio_mean)} min {fmt(self.detection_ratio_min)}"
            f" (over {self.detection_steps} steps; {self.incomplete_steps} steps with missing detections, "
            f"{self.ignored_messages} messages ignored)"
        )


@dataclass
class _Pending:
    gt: GroundTruthSeries | None = None
    status: dict[int, tuple[int, float, float]] | None = None


class LiveJudge:
    """Collects the ground truth and detections of a run as they arrive; see the module docstring."""

    def __init__(self, *, lag_steps: int = DEFAULT_LAG_STEPS) -> None:
        if lag_steps < 0:
            raise ValueError(f"lag_steps must be >= 0, got {lag_steps}")
        self.lag_steps = lag_steps
        self._pending: dict[int, _Pending] = {}
        self._completed: dict[int, StepRatio] = {}  # finished, not yet handed back (an earlier step is open)
        self._done: set[int] = set()
        self._results: list[StepRatio] = []
        self._first_heard: dict[int, int] = {}  # camera -> the earliest step of its detections so far
        self.ignored = 0

    @property
    def results(self) -> list[StepRatio]:
        """Every step handed back so far, in step order."""
        return list(self._results)

    def add_ground_truth(self, gt: GroundTruthSeries) -> list[StepRatio]:
        """Ground truth of one step (a one-row series); returns the steps this completes."""
        if gt.n_steps != 1:
            raise ValueError(f"add_ground_truth takes one step at a time, got {gt.n_steps} rows")
        step = int(gt.steps[0])
        entry = self._pending.setdefault(step, _Pending()) if step not in self._done else None
        if entry is None or entry.gt is not None:
            self.ignored += 1
            return []
        entry.gt = gt
        self._complete_if_ready(step)
        for old in sorted(s for s in self._pending if s <= step - self.lag_steps):
            if self._pending[old].gt is not None:
                self._finish(old)
            else:  # detections of a step whose ground truth never came (e.g. before the judge started)
                self.ignored += len(self._pending.pop(old).status or {})
                self._done.add(old)
        return self._drain()

    def add_detection(self, step: int, agent_id: int, status: int, u: float, v: float) -> list[StepRatio]:
        """A camera's detection (status DETECTED / NOT_VISIBLE / DROPPED, centred (u, v) [px]); completed steps."""
        if step in self._done or status not in (DETECTED, NOT_VISIBLE, DROPPED):
            self.ignored += 1
            return []
        entry = self._pending.setdefault(step, _Pending())
        if entry.status is None:
            entry.status = {}
        if agent_id in entry.status or (entry.gt is not None and agent_id not in entry.gt.agent_ids):
            self.ignored += 1
            return []
        entry.status[agent_id] = (int(status), float(u), float(v))
        self._first_heard[agent_id] = min(step, self._first_heard.get(agent_id, step))
        self._complete_if_ready(step)
        return self._drain()

    def flush(self) -> list[StepRatio]:
        """Complete every step that has its ground truth with what it has (end of the run); hand all back."""
        for step in sorted(s for s, e in self._pending.items() if e.gt is not None):
            self._finish(step)
        return self._drain()

    def _complete_if_ready(self, step: int) -> None:
        entry = self._pending[step]
        if entry.gt is not None and entry.status is not None and set(entry.status) >= {
            int(i) for i in entry.gt.agent_ids
        }:
            self._finish(step)

    def _drain(self) -> list[StepRatio]:
        """The finished steps with no open step (one with ground truth, not finished) before them."""
        open_steps = [s for s, e in self._pending.items() if e.gt is not None]
        first_open = min(open_steps) if open_steps else None
        out = [self._completed.pop(s) for s in sorted(self._completed) if first_open is None or s < first_open]
        self._results.extend(out)
        return out

    def _finish(self, step: int) -> StepRatio:
        entry = self._pending.pop(step)
        assert entry.gt is not None
        gt = entry.gt
        got = entry.status or {}
        ids = gt.agent_ids
        status = np.array([[got.get(int(i), (MISSING, math.nan, math.nan))[0] for i in ids]], dtype=np.int64)
        uv = np.array([[got[int(i)][1:] if int(i) in got and got[int(i)][0] == DETECTED else (math.nan, math.nan)
                        for i in ids]], dtype=float)
        det = DetectionSeries(steps=gt.steps, agent_ids=ids, status=status, uv=uv)
        known = all(self._first_heard.get(int(i), step + 1) <= step for i in ids)
        result = StepRatio(
            step=step, view_ratio=float(view_ratio(gt)[0]),
            detection_ratio=float(detection_ratio(det)[0]) if known else math.nan,
            detections=sum(1 for i in ids if int(i) in got), n_cameras=int(ids.size),
        )
        self._done.add(step)
        self._completed[step] = result
        return result

    def summary(self) -> LiveSummary:
        """Mean and min of the view and detection ratios over the completed steps."""
        if not self._results:
            return LiveSummary(0, None, None, None, None, 0, self.ignored)
        view = np.array([r.view_ratio for r in self._results])
        det = np.array([r.detection_ratio for r in self._results if not math.isnan(r.detection_ratio)])
        return LiveSummary(
            steps=len(self._results),
            view_ratio_mean=float(view.mean()), view_ratio_min=float(view.min()),
            detection_ratio_mean=float(det.mean()) if det.size else None,
            detection_ratio_min=float(det.min()) if det.size else None,
            incomplete_steps=sum(1 for r in self._results if not r.complete),
            ignored_messages=self.ignored,
            detection_steps=int(det.size),
        )
