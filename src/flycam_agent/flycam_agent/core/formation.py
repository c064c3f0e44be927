"""Distributed formation control (SPEC 4, paper Sec. V, Eq. 5-10), for one agent.

- Graph: each agent knows its k nearest neighbours on the ring of ids 1..n (``ring_neighbours``).
- Eq. 5: v_i(k) = mean of the neighbours' predictions v'_j(k); the agent itself is not included.
- Eq. 6: candidates x_cg,i = x_i(k-1) + v_i(k) dk and x_cg,j = x_i(k-1) + r_ij(k-1) + v_j(k) dk,
  all in agent i's odometry frame (its axes are ENU, so ENU vectors add to it).
- Eq. 7: p_c = the point of Gamma(x_cg,j, d_ij(0)) ∩ Gamma(x_cg,q, d_iq(0)) closest to x_cg,i,
  in the horizontal plane (z of p_c = z of x_cg,i); an empty intersection gives p_c = x_cg,i.
- Eq. 8-9 with signed errors e_ij = |x_cg,i - x_cg,j|_xy - d_ij(0): the goal is x_cg,i if
  e_ij > epsilon or e_iq > epsilon, else p_c. A neighbour nearer than d_ij(0) (negative error)
  therefore takes the circle rule, exactly as the equations are written.
- Eq. 10 and the other heading modes of SPEC 4: ``goal_heading``, ``velocity_heading``.

Pure numpy: no rclpy, no message types.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from flycam_agent.common.contract import HEADING_MODES, GoalBranch, ring_neighbours
from flycam_agent.common.geometry import FloatArray
from flycam_agent.core.checks import as_finite_float, as_vector3
from flycam_agent.core.thrust import horizontal_unit

__all__ = [
    "CIRCLE_COINCIDENT_DISTANCE",
    "CIRCLE_TANGENT_TOLERANCE",
    "GOAL_HEADING_MIN_DISTANCE",
    "HEADING_MODES",
    "VELOCITY_HEADING_MIN_SPEED",
    "GoalBranch",
    "GoalSelection",
    "candidate_goal",
    "circle_intersection",
    "closest_point",
    "consensus_velocity",
    "goal_heading",
    "horizontal_distance",
    "neighbour_candidate",
    "ring_neighbours",
    "select_goal",
    "velocity_heading",
]

GOAL_HEADING_MIN_DISTANCE = 1e-3
"""[m] A goal nearer than this (horizontally) keeps the previous heading (Eq. 10 undefined)."""
VELOCITY_HEADING_MIN_SPEED = 1e-3
"""[m/s] A horizontal speed below this keeps the previous heading in the "velocity" mode."""
CIRCLE_COINCIDENT_DISTANCE = 1e-12
"""[m] Circle centres nearer than this are coincident: no (or infinitely many) intersections, treated as none."""
CIRCLE_TANGENT_TOLERANCE = 1e-12
"""Relative tolerance on h^2 (squared half chord) of the intersection, in units of max(r1, r2, d)^2:
|h^2| below it is a tangency (one point), so rounding near tangency neither loses nor doubles the point."""
_CIRCLE_NEIGHBOURS = 2


def consensus_velocity(
    neighbour_predictions: Sequence[FloatArray] | Mapping[int, FloatArray], own_prediction: FloatArray
) -> FloatArray:
    """Eq. 5: v_i(k) [m/s, ENU] = mean of the neighbours' v'_j(k) [m/s, ENU] (the agent not included).

    With no neighbour value at all (every share lost), v_i(k) = the agent's own v'_i(k). The
    vertical component is 0 (SPEC 3.5).
    """
    values = (
        list(neighbour_predictions.values())
        if isinstance(neighbour_predictions, Mapping)
        else list(neighbour_predictions)
    )
    if not values:
        out = as_vector3(own_prediction, "own_prediction")
    else:
        out = np.mean([as_vector3(v, "neighbour prediction") for v in values], axis=0)
    out[2] = 0.0
    return out


def candidate_goal(position: FloatArray, velocity: FloatArray, dt: float) -> FloatArray:
    """Eq. 6: x_cg,i = x_i(k-1) [m, odom] + v_i(k) [m/s, ENU] * dt [s]."""
    return np.asarray(position, dtype=float) + np.asarray(velocity, dtype=float) * dt


def neighbour_candidate(
    position: FloatArray, relative_position: FloatArray, velocity: FloatArray, dt: float
) -> FloatArray:
    """Eq. 6: x_cg,j = x_i(k-1) [m, odom of i] + r_ij(k-1) [m, ENU, i to j] + v_j(k) [m/s, ENU] * dt [s]."""
    return (
        np.asarray(position, dtype=float)
        + np.asarray(relative_position, dtype=float)
        + np.asarray(velocity, dtype=float) * dt
    )


def horizontal_distance(a: FloatArray, b: FloatArray) -> float:
    """Distance [m] between the xy parts of two points."""
    return math.hypot(float(a[0]) - float(b[0]), float(a[1]) - float(b[1]))


def circle_intersection(
    c1: FloatArray | Sequence[float], r1: float, c2: FloatArray | Sequence[float], r2: float
) -> tuple[FloatArray, ...]:
    """Intersection points of two circles in the horizontal plane.

    Args:
        c1, c2: centres [m]; only x and y are used (2- or 3-vectors).
        r1, r2: radii [m], >= 0.

    Returns:
        0, 1 (tangent, within ``CIRCLE_TANGENT_TOLERANCE``) or 2 points, each an (x, y) array of
        shape (2,). Coincident centres give no point (none or infinitely many: treated as none).
    """
    p1 = np.asarray(c1, dtype=float)[:2]
    p2 = np.asarray(c2, dtype=float)[:2]
    if p1.shape != (2,) or p2.shape != (2,) or not (np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))):
        raise ValueError(f"circle centres must be finite 2- or 3-vectors, got {c1!r} and {c2!r}")
    for name, radius in (("r1", r1), ("r2", r2)):
        if not (math.isfinite(radius) and radius >= 0.0):
            raise ValueError(f"circle radius {name} must be finite and >= 0, got {radius}")
    delta = p2 - p1
    d = float(math.hypot(float(delta[0]), float(delta[1])))
    if d < CIRCLE_COINCIDENT_DISTANCE:
        return ()
    a = (d * d + r1 * r1 - r2 * r2) / (2.0 * d)
    h2 = r1 * r1 - a * a
    scale = max(r1, r2, d)
    tolerance = CIRCLE_TANGENT_TOLERANCE * scale * scale
    unit = delta / d
    base = p1 + a * unit
    if h2 < -tolerance:
        return ()
    if h2 <= tolerance:
        return (base,)
    h = math.sqrt(h2)
    normal = np.array([-unit[1], unit[0]])
    return (base + h * normal, base - h * normal)


def closest_point(points: Sequence[FloatArray], reference: FloatArray) -> FloatArray | None:
    """The (x, y) point of ``points`` nearest (horizontally) to ``reference``; None if there is none.

    Ties go to the first point.
    """
    best: FloatArray | None = None
    best_distance = math.inf
    for point in points:
        distance = horizontal_distance(point, reference)
        if distance < best_distance:
            best, best_distance = point, distance
    return best


@dataclass(frozen=True)
class GoalSelection:
    """Outcome of Eq. 7-9.

    Attributes:
        goal: x_g,i [m], same frame as the candidate (agent's odometry frame), shape (3,).
        branch: which rule gave the goal.
        candidate: x_cg,i [m], shape (3,).
        p_c: circle point of Eq. 7 [m], shape (3,), z of the candidate; x_cg,i when the circles
            do not meet or there are fewer than two neighbours.
        e_ij: signed error of the first neighbour [m] (Eq. 9); NaN without two neighbours.
        e_iq: signed error of the second neighbour [m] (Eq. 9); NaN without two neighbours.
    """

    goal: FloatArray
    branch: GoalBranch
    candidate: FloatArray
    p_c: FloatArray
    e_ij: float
    e_iq: float


def select_goal(candidate: FloatArray, neighbours: Sequence[tuple[FloatArray, float]], epsilon: float) -> GoalSelection:
    """Eq. 7-9: choose the goal from the candidate and the neighbours' candidates.

    Args:
        candidate: x_cg,i [m], shape (3,).
        neighbours: (x_cg,j [m] (3,), d_ij(0) [m]) pairs in priority order; the first two are used
            (j and q of Eq. 7); fewer than two gives the NO_NEIGHBOURS branch.
        epsilon: separation tolerance [m], >= 0.
    """
    x_cg = as_vector3(candidate, "candidate")
    eps = as_finite_float(epsilon, "epsilon")
    if eps < 0.0:
        raise ValueError(f"epsilon must be >= 0, got {eps}")
    if len(neighbours) < _CIRCLE_NEIGHBOURS:
        return GoalSelection(x_cg.copy(), GoalBranch.NO_NEIGHBOURS, x_cg.copy(), x_cg.copy(), math.nan, math.nan)
    (x_j, d_j), (x_q, d_q) = neighbours[0], neighbours[1]
    x_j = as_vector3(x_j, "neighbour candidate x_cg,j")
    x_q = as_vector3(x_q, "neighbour candidate x_cg,q")
    d_j = as_finite_float(d_j, "d_ij(0)")
    d_q = as_finite_float(d_q, "d_iq(0)")
    e_ij = horizontal_distance(x_cg, x_j) - d_j
    e_iq = horizontal_distance(x_cg, x_q) - d_q
    nearest = closest_point(circle_intersection(x_j, d_j, x_q, d_q), x_cg)
    p_c = x_cg.copy() if nearest is None else np.array([nearest[0], nearest[1], x_cg[2]])
    if e_ij > eps or e_iq > eps:
        return GoalSelection(x_cg.copy(), GoalBranch.CANDIDATE, x_cg.copy(), p_c, e_ij, e_iq)
    branch = GoalBranch.NO_INTERSECTION if nearest is None else GoalBranch.CIRCLE
    return GoalSelection(p_c.copy(), branch, x_cg.copy(), p_c, e_ij, e_iq)


def goal_heading(goal: FloatArray, position: FloatArray, previous: FloatArray) -> FloatArray:
    """Eq. 10: unit horizontal b1 [ENU] along x_g,i - x_i(k-1) (both [m], same frame).

    Keeps ``previous`` (unit horizontal) when the horizontal move is shorter than 1 mm.
    """
    delta = np.asarray(goal, dtype=float) - np.asarray(position, dtype=float)
    if math.hypot(float(delta[0]), float(delta[1])) < GOAL_HEADING_MIN_DISTANCE:
        return np.array(previous, dtype=float)
    return horizontal_unit(delta)


def velocity_heading(velocity: FloatArray, previous: FloatArray) -> FloatArray:
    """Unit horizontal b1 [ENU] along v_i(k) [m/s, ENU]; keeps ``previous`` below 1e-3 m/s horizontal speed."""
    v = np.asarray(velocity, dtype=float)
    if math.hypot(float(v[0]), float(v[1])) < VELOCITY_HEADING_MIN_SPEED:
        return np.array(previous, dtype=float)
    return horizontal_unit(v)
