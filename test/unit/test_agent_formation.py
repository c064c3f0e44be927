"""Formation control, Eq. 5-10 (flycam_agent.core.formation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flycam_agent.core.formation import (
    GoalBranch,
    candidate_goal,
    circle_intersection,
    closest_point,
    consensus_velocity,
    goal_heading,
    neighbour_candidate,
    ring_neighbours,
    select_goal,
    velocity_heading,
)

EPS = 0.1
RNG_SEED = 7


def as_set(points: tuple[np.ndarray, ...]) -> list[tuple[float, float]]:
    return sorted((round(float(p[0]), 9), round(float(p[1]), 9)) for p in points)


# ----------------------------------------------------------------------------- ring graph
def test_ring_neighbours_n6() -> None:
    assert ring_neighbours(6, 1) == (6, 2)
    assert ring_neighbours(6, 3) == (2, 4)
    assert ring_neighbours(6, 6) == (5, 1)
    for i in range(1, 7):
        nbrs = ring_neighbours(6, i)
        assert i not in nbrs
        for j in nbrs:  # the graph is symmetric
            assert i in ring_neighbours(6, j)


def test_ring_neighbours_k4_nearest_first() -> None:
    assert ring_neighbours(8, 1, k=4) == (8, 2, 7, 3)
    assert ring_neighbours(5, 3, k=4) == (2, 4, 1, 5)
    assert ring_neighbours(3, 2) == (1, 3)


@pytest.mark.parametrize(
    ("n", "agent_id", "k", "match"),
    [(2, 1, 2, "ring size"), (6, 0, 2, "agent_id"), (6, 7, 2, "agent_id"), (6, 1, 3, "even"), (6, 1, 6, "< n")],
)
def test_ring_neighbours_rejects(n: int, agent_id: int, k: int, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ring_neighbours(n, agent_id, k)


# ----------------------------------------------------------------------------- Eq. 5, 6
def test_consensus_is_neighbour_mean_without_self() -> None:
    own = np.array([10.0, 10.0, 0.0])
    out = consensus_velocity({2: np.array([1.0, 2.0, 0.0]), 6: np.array([3.0, -2.0, 0.0])}, own)
    assert np.array_equal(out, [2.0, 0.0, 0.0])  # the own 10 m/s does not enter the mean
    assert np.array_equal(consensus_velocity([np.array([1.0, 2.0, 0.5])], own), [1.0, 2.0, 0.0])
    assert np.array_equal(consensus_velocity({}, own), own)


def test_candidates_eq6() -> None:
    x = np.array([1.0, 2.0, 0.0])
    assert np.allclose(candidate_goal(x, np.array([2.0, 0.0, 0.0]), 0.04), [1.08, 2.0, 0.0])
    r = np.array([-3.0, 4.0, 0.0])
    assert np.allclose(neighbour_candidate(x, r, np.array([0.0, -1.0, 0.0]), 0.04), [-2.0, 5.96, 0.0])


# ----------------------------------------------------------------------------- Eq. 7
def test_circle_two_points() -> None:
    pts = circle_intersection((0.0, 0.0), 5.0, (8.0, 0.0), 5.0)
    assert as_set(pts) == [(4.0, -3.0), (4.0, 3.0)]


def test_circle_external_and_internal_tangency() -> None:
    ext = circle_intersection((0.0, 0.0), 3.0, (5.0, 0.0), 2.0)
    assert len(ext) == 1 and np.allclose(ext[0], [3.0, 0.0])
    inner = circle_intersection((0.0, 0.0), 5.0, (2.0, 0.0), 3.0)
    assert len(inner) == 1 and np.allclose(inner[0], [5.0, 0.0])


@pytest.mark.parametrize(
    ("c2", "r2"),
    [((5.0, 0.0), 1.0), ((0.5, 0.5), 1.0), ((0.0, 0.0), 1.0), ((0.0, 0.0), 3.0)],
    ids=["disjoint", "inside", "concentric", "coincident"],
)
def test_circle_no_intersection(c2: tuple[float, float], r2: float) -> None:
    assert circle_intersection((0.0, 0.0), 3.0, c2, r2) == ()


def test_circle_tangency_is_robust_to_rounding() -> None:
    """Tangent configurations in random poses give exactly one point, at the right place."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        r1, r2 = rng.uniform(0.5, 30.0, size=2)
        angle = rng.uniform(-math.pi, math.pi)
        c1 = rng.uniform(-100.0, 100.0, size=2)
        unit = np.array([math.cos(angle), math.sin(angle)])
        c2 = c1 + (r1 + r2) * unit
        pts = circle_intersection(c1, r1, c2, r2)
        assert len(pts) == 1
        assert np.allclose(pts[0], c1 + r1 * unit, atol=1e-6)


def test_circle_points_lie_on_both_circles_and_are_symmetric() -> None:
    rng = np.random.default_rng(RNG_SEED + 1)
    checked = 0
    for _ in range(300):
        c1, c2 = rng.uniform(-20.0, 20.0, size=(2, 2))
        r1, r2 = rng.uniform(0.1, 25.0, size=2)
        pts = circle_intersection(c1, r1, c2, r2)
        d = float(np.linalg.norm(c2 - c1))
        expect_two = abs(r1 - r2) + 1e-6 < d < r1 + r2 - 1e-6
        expect_none = d > r1 + r2 + 1e-6 or d < abs(r1 - r2) - 1e-6
        if expect_two:
            assert len(pts) == 2
            checked += 1
        if expect_none:
            assert pts == ()
        for p in pts:
            assert np.linalg.norm(p - c1) == pytest.approx(r1, abs=1e-6)
            assert np.linalg.norm(p - c2) == pytest.approx(r2, abs=1e-6)
        assert as_set(circle_intersection(c2, r2, c1, r1)) == as_set(pts)
    assert checked > 50


def test_circle_ignores_z_and_validates() -> None:
    pts = circle_intersection((0.0, 0.0, 10.0), 5.0, (8.0, 0.0, -3.0), 5.0)
    assert as_set(pts) == [(4.0, -3.0), (4.0, 3.0)]
    with pytest.raises(ValueError, match="radius r2"):
        circle_intersection((0.0, 0.0), 1.0, (1.0, 0.0), -1.0)
    with pytest.raises(ValueError, match="centres"):
        circle_intersection((math.nan, 0.0), 1.0, (1.0, 0.0), 1.0)


def test_closest_point() -> None:
    pts = (np.array([4.0, 3.0]), np.array([4.0, -3.0]))
    lower = closest_point(pts, np.array([0.0, -1.0, 7.0]))
    upper = closest_point(pts, np.array([0.0, 1.0]))
    assert lower is not None and upper is not None
    assert np.array_equal(lower, [4.0, -3.0])
    assert np.array_equal(upper, [4.0, 3.0])
    assert closest_point((), np.zeros(2)) is None


# ----------------------------------------------------------------------------- Eq. 8-9
def test_eq8_takes_circle_point_closest_to_candidate() -> None:
    # neighbours' candidates at (0, 0) and (8, 0), d(0) = 5: circles meet at (4, +-3)
    x_cg = np.array([4.05, -2.98, 10.0])
    sel = select_goal(x_cg, [(np.array([0.0, 0.0, 10.0]), 5.0), (np.array([8.0, 0.0, 10.0]), 5.0)], EPS)
    assert sel.branch == GoalBranch.CIRCLE
    assert np.allclose(sel.goal, [4.0, -3.0, 10.0])
    assert np.array_equal(sel.goal, sel.p_c)
    assert sel.p_c[2] == x_cg[2]  # z of p_c from the candidate
    assert np.array_equal(sel.candidate, x_cg)
    assert sel.e_ij == pytest.approx(math.hypot(4.05, 2.98) - 5.0)
    assert sel.e_iq == pytest.approx(math.hypot(3.95, 2.98) - 5.0)
    assert abs(sel.e_ij) <= EPS and abs(sel.e_iq) <= EPS


def test_eq8_error_above_epsilon_keeps_candidate() -> None:
    x_cg = np.array([4.0, -3.2, 0.0])  # 0.2 m further than 5 m from (0,0) -> e_ij ~ +0.12
    sel = select_goal(x_cg, [(np.zeros(3), 5.0), (np.array([8.0, 0.0, 0.0]), 5.0)], EPS)
    assert sel.e_ij > EPS
    assert sel.branch == GoalBranch.CANDIDATE
    assert np.array_equal(sel.goal, x_cg)
    assert np.allclose(sel.p_c, [4.0, -3.0, 0.0])  # still computed, for the record


def test_eq8_negative_error_beyond_epsilon_still_takes_circle() -> None:
    """Signed errors: a neighbour 1 m too close is not '> epsilon', so the circle rule applies."""
    x_cg = np.array([4.0, -2.0, 0.0])
    sel = select_goal(x_cg, [(np.zeros(3), 5.0), (np.array([8.0, 0.0, 0.0]), 5.0)], EPS)
    assert sel.e_ij < -EPS and sel.e_iq < -EPS
    assert sel.branch == GoalBranch.CIRCLE
    assert np.allclose(sel.goal, [4.0, -3.0, 0.0])


def test_eq8_no_intersection_keeps_candidate() -> None:
    x_cg = np.array([0.0, 0.0, 3.0])
    # each error 0.05 m <= epsilon but the circles miss each other by 0.1 m
    sel = select_goal(x_cg, [(np.array([-1.05, 0.0, 3.0]), 1.0), (np.array([1.05, 0.0, 3.0]), 1.0)], EPS)
    assert sel.branch == GoalBranch.NO_INTERSECTION
    assert np.array_equal(sel.goal, x_cg) and np.array_equal(sel.p_c, x_cg)
    # one circle inside the other, both errors negative
    sel = select_goal(x_cg, [(np.zeros(3), 5.0), (np.array([0.5, 0.0, 0.0]), 1.0)], EPS)
    assert sel.branch == GoalBranch.NO_INTERSECTION


def test_eq8_uses_first_two_neighbours_and_needs_two() -> None:
    x_cg = np.array([4.0, -3.0, 0.0])
    good = [(np.zeros(3), 5.0), (np.array([8.0, 0.0, 0.0]), 5.0)]
    far = (np.array([100.0, 0.0, 0.0]), 1.0)  # would give an error of ~96 m
    assert select_goal(x_cg, [*good, far], EPS).branch == GoalBranch.CIRCLE
    assert select_goal(x_cg, [good[0], far, good[1]], EPS).branch == GoalBranch.CANDIDATE
    single = select_goal(x_cg, good[:1], EPS)
    assert single.branch == GoalBranch.NO_NEIGHBOURS
    assert np.array_equal(single.goal, x_cg)
    assert math.isnan(single.e_ij) and math.isnan(single.e_iq)
    assert select_goal(x_cg, [], EPS).branch == GoalBranch.NO_NEIGHBOURS


def test_branch_codes_match_goal_msg() -> None:
    assert [b.value for b in GoalBranch] == [0, 1, 2, 3]
    assert [b.name for b in GoalBranch] == ["CANDIDATE", "CIRCLE", "NO_INTERSECTION", "NO_NEIGHBOURS"]


# ----------------------------------------------------------------------------- Eq. 10 and modes
def test_goal_heading() -> None:
    prev = np.array([0.0, 1.0, 0.0])
    x = np.array([1.0, 1.0, 5.0])
    assert np.array_equal(goal_heading(x + np.array([0.0005, 0.0, 0.0]), x, prev), prev)  # 0.5 mm: keep
    assert np.array_equal(goal_heading(x + np.array([0.0, 0.0, 3.0]), x, prev), prev)  # vertical only: keep
    out = goal_heading(x + np.array([3.0, -4.0, 2.0]), x, prev)
    assert np.allclose(out, [0.6, -0.8, 0.0])


def test_velocity_heading() -> None:
    prev = np.array([1.0, 0.0, 0.0])
    assert np.allclose(velocity_heading(np.array([0.0, -2.0, 0.0]), prev), [0.0, -1.0, 0.0])
    assert np.array_equal(velocity_heading(np.array([0.0005, 0.0005, 0.0]), prev), prev)
    assert np.allclose(velocity_heading(np.array([1.0, 1.0, 0.0]), prev), [math.sqrt(0.5), math.sqrt(0.5), 0.0])
