"""Plane geometry of the cone: membership, wall sliding, swept crossings, the AC."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cone_env.geometry import (
    angle,
    apollonius_circle,
    clamp_to_disc,
    in_environment,
    in_sector,
    in_target,
    project_to_environment,
    put_rows,
    segment_circle_crossing,
    slide_in_sector,
    unit,
    wall_frames,
)
from cone_env.params import GameParams

CONES = [math.pi / 3, 0.05, math.pi / 2, 2.5, 3.1]
CONE_IDS = ["paper", "narrow", "right", "nonconvex2.5", "nonconvex3.1"]


def _wall(phi: float, k: int) -> np.ndarray:
    """Unit direction of wall ``k`` (0: +phi, 1: -phi), written out independently."""
    sgn = 1.0 if k == 0 else -1.0
    return np.array([math.cos(sgn * phi), math.sin(sgn * phi)])


def _outward_normal(phi: float, k: int) -> np.ndarray:
    """Unit normal of wall ``k`` pointing out of the sector."""
    sgn = 1.0 if k == 0 else -1.0
    a = sgn * phi + sgn * math.pi / 2  # rotate the wall direction away from the sector
    return np.array([math.cos(a), math.sin(a)])


def _true_in_sector(x: np.ndarray, phi: float) -> np.ndarray:
    return np.abs(np.arctan2(x[..., 1], x[..., 0])) <= phi


def _chord_leaves_sector(p: np.ndarray, q: np.ndarray, phi: float) -> np.ndarray:
    """Exact test whether the chord ``p -> q`` (both in the sector) leaves it.

    The complement of the sector is a convex wedge: the points outside the lines
    of both walls (non-convex cone) or outside either line (convex cone). Along the
    chord each signed distance is linear in ``lam``, so the set of ``lam`` where it
    is negative is an interval; the chord leaves the sector iff these intervals
    meet (non-convex) or one is non-empty (convex) inside (0, 1).
    """
    lo = np.zeros((len(p), 2))
    hi = np.ones((len(p), 2))
    for k in (0, 1):
        m = _outward_normal(phi, k)
        a = -(p @ m)  # >= 0: inside wall k's line
        b = -(q @ m) - a
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.where(b != 0, -a / b, np.inf)
        # f(lam) = a + b lam < 0 on (root, 1] if b < 0, on [0, root) if b > 0
        lo[:, k] = np.where(b < 0, np.maximum(root, 0.0), np.where(a < 0, 0.0, 1.0))
        hi[:, k] = np.where(b > 0, np.minimum(root, 1.0), np.where(b < 0, 1.0, 0.0))
        hi[:, k] = np.where((b == 0) & (a < 0), 1.0, hi[:, k])
    eps = 1e-9
    if phi > math.pi / 2:
        return np.minimum(hi[:, 0], hi[:, 1]) - np.maximum(lo[:, 0], lo[:, 1]) > eps
    return ((hi - lo) > eps).any(axis=1)


# ----------------------------------------------------------------- membership
def test_unit_and_angle() -> None:
    th = np.array([-3.0, -1.0, 0.0, 0.5, 3.0])
    u = unit(th)
    assert u.shape == (5, 2)
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), 1.0)
    np.testing.assert_allclose(angle(3.0 * u), th)


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_in_sector_edges(phi: float) -> None:
    r = np.array([1e-3, 1.0, 7.0, 14.0])
    on_walls = np.concatenate([r[:, None] * _wall(phi, 0), r[:, None] * _wall(phi, 1)])
    assert in_sector(on_walls, phi).all()
    assert in_sector(np.zeros(2), phi)  # the apex
    inside = r[:, None] * unit(np.full(4, phi - 1e-6))
    assert in_sector(inside, phi).all()
    # 1e-6 rad outside the walls is 1e-9 .. 1.4e-5 length units: outside the tolerance
    # except at the smallest radius
    outside = np.concatenate([r[1:, None] * unit(np.full(3, s * (phi + 1e-6))) for s in (1, -1)])
    assert not in_sector(outside, phi).any()
    assert not in_sector(np.array([-1.0, 0.0]), phi)  # the negative x-axis is never inside
    # random points against atan2
    rng = np.random.default_rng(0)
    x = rng.uniform(-15, 15, (4000, 2))
    margin = np.abs(np.abs(np.arctan2(x[:, 1], x[:, 0])) - phi) > 1e-6
    np.testing.assert_array_equal(in_sector(x, phi)[margin], _true_in_sector(x, phi)[margin])


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_in_target_and_environment_edges(phi: float) -> None:
    p = GameParams(phi=phi)
    for k in (0, 1):
        w = _wall(phi, k)
        assert in_target(p.r0 * w, p) and in_environment(p.r0 * w, p)
        assert not in_target((p.r0 + 1e-6) * w, p)
        assert in_environment(p.r_out * w, p)
        assert not in_environment((p.r_out + 1e-6) * w, p)
    for r in (0.0, p.r0 - 1e-9, p.r0):
        assert in_target(np.array([r, 0.0]), p)
    assert not in_target(np.array([p.r0 + 1e-6, 0.0]), p)
    assert in_environment(np.array([p.r_out, 0.0]), p)
    assert not in_environment(np.array([p.r_out + 1e-6, 0.0]), p)
    assert not in_environment(np.array([-1.0, 0.0]), p)
    # vectorised over a leading shape
    x = np.zeros((3, 4, 2))
    assert in_environment(x, p).shape == (3, 4)


def test_wall_frames_are_cached_and_read_only() -> None:
    w, n = wall_frames(0.7)
    assert wall_frames(0.7)[0] is w
    with pytest.raises(ValueError):
        w[0, 0] = 1.0
    np.testing.assert_allclose(w[0], _wall(0.7, 0))
    np.testing.assert_allclose(w[1], _wall(0.7, 1))
    # inward normals: a point just inside wall k has n[k] . x > 0
    for k in (0, 1):
        np.testing.assert_allclose(n[k], -_outward_normal(0.7, k), atol=1e-15)


# ---------------------------------------------------------------- wall slides
@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_move_into_wall_ends_at_projection_of_target(phi: float) -> None:
    rng = np.random.default_rng(1)
    for k in (0, 1):
        w, out = _wall(phi, k), _outward_normal(phi, k)
        # start strictly inside, close to wall k, far from the apex
        s0 = rng.uniform(1.0, 13.0, 200)
        d0 = rng.uniform(1e-3, 0.05, 200)
        p = s0[:, None] * w - d0[:, None] * out
        step = rng.uniform(0.06, 0.3, 200)
        tang = rng.uniform(-0.2, 0.2, 200)
        q = p + step[:, None] * out + tang[:, None] * w
        end = slide_in_sector(p, q, phi)
        expected = (q @ w)[:, None] * w  # projection of the target onto the wall line
        np.testing.assert_allclose(end, expected, atol=1e-12)
        assert in_sector(end, phi).all()
        assert (np.linalg.norm(end - p, axis=1) <= np.linalg.norm(q - p, axis=1) + 1e-12).all()


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_move_along_a_wall_stays_on_it(phi: float) -> None:
    for k in (0, 1):
        w = _wall(phi, k)
        s = np.linspace(0.5, 13.0, 50)
        p = s[:, None] * w
        end = slide_in_sector(p, p + 0.05 * w, phi)
        np.testing.assert_allclose(end, (s + 0.05)[:, None] * w, atol=1e-12)
        assert in_sector(end, phi).all()


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_standing_still_on_a_wall(phi: float) -> None:
    # zero moves of players resting on a wall (signed distance +-1e-16 by rounding):
    # nothing happens (up to rounding), and no 0/0 (pytest turns the RuntimeWarning
    # into an error)
    s = np.linspace(0.01, 14.0, 200)
    for k in (0, 1):
        p = s[:, None] * wall_frames(phi)[0][k]
        for i in range(len(p)):
            end = slide_in_sector(p[i : i + 1], p[i : i + 1].copy(), phi)
            np.testing.assert_allclose(end, p[i : i + 1], rtol=0, atol=1e-12)
        end = slide_in_sector(p, p.copy(), phi)
        np.testing.assert_allclose(end, p, rtol=0, atol=1e-12)
        assert in_sector(end, phi, tol=1e-9).all()


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_player_resting_on_a_wall_cannot_push_through_it(phi: float) -> None:
    # A player that slid onto a wall sits there up to rounding: its signed distance to
    # the wall line may come out as -1e-16. Pushing on into the wall must not let it
    # through (the move slides: the end point is the projection of the target).
    s = np.linspace(0.01, 14.0, 400)
    for k in (0, 1):
        w, out = _wall(phi, k), _outward_normal(phi, k)
        p = s[:, None] * wall_frames(phi)[0][k]  # on the wall, as the library computes it
        q = p + 0.05 * out + 0.02 * w
        # one by one, as the PettingZoo envs (batches of one) call it
        end = np.concatenate([slide_in_sector(p[i : i + 1], q[i : i + 1], phi) for i in range(400)])
        assert in_sector(end, phi, tol=1e-9).all(), (
            f"wall {k}: {np.count_nonzero(~in_sector(end, phi, 1e-9))} of 400 pushes "
            f"went through, e.g. {p[~in_sector(end, phi, 1e-9)][0]} -> "
            f"{end[~in_sector(end, phi, 1e-9)][0]}"
        )
        np.testing.assert_allclose(end, (s + 0.02)[:, None] * w, atol=1e-9)


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_slide_rows_do_not_depend_on_their_batch_neighbours(phi: float) -> None:
    # BatchGame promises that a game's episode depends only on its own seed and
    # actions; the slide is computed for the whole batch at once, so each row's
    # result must be the same bits as a batch of one
    rng = np.random.default_rng(8)
    n = 300
    s = rng.uniform(0.0, 14.0, n)
    k = rng.integers(0, 2, n)
    w_lib = wall_frames(phi)[0]
    p = np.where(
        (rng.uniform(size=n) < 0.5)[:, None],
        s[:, None] * w_lib[k],  # on a wall (as the library places players there)
        s[:, None] * unit(rng.uniform(-phi, phi, n)),  # anywhere inside
    )
    q = p + rng.uniform(0.0, 0.3, (n, 1)) * unit(rng.uniform(-np.pi, np.pi, n))
    batch = slide_in_sector(p, q, phi)
    single = np.concatenate([slide_in_sector(p[i : i + 1], q[i : i + 1], phi) for i in range(n)])
    np.testing.assert_array_equal(batch, single)


@pytest.mark.parametrize("phi", [math.pi / 3, 0.05, math.pi / 2], ids=["paper", "narrow", "right"])
def test_moves_through_the_apex_of_a_convex_cone(phi: float) -> None:
    # straight through the apex: the walls stop the player at the apex
    p = np.array([[0.1, 0.0], [0.3, 0.0]])
    q = np.array([[-1.0, 0.0], [-0.3, 0.0]])
    np.testing.assert_allclose(slide_in_sector(p, q, phi), 0.0, atol=1e-12)
    # random moves that pass near the apex: the end is inside the sector, no farther
    # from the start than the command, and equal to the target when that is inside
    rng = np.random.default_rng(2)
    r = rng.uniform(0.0, 0.1, 3000)
    p = r[:, None] * unit(rng.uniform(-phi, phi, 3000))
    q = p + rng.uniform(0.05, 0.3, 3000)[:, None] * unit(rng.uniform(-np.pi, np.pi, 3000))
    end = slide_in_sector(p, q, phi)
    assert in_sector(end, phi, tol=1e-9).all()
    assert (np.linalg.norm(end - p, axis=1) <= np.linalg.norm(q - p, axis=1) + 1e-12).all()
    keep = _true_in_sector(q, phi)
    np.testing.assert_array_equal(end[keep], q[keep])


@pytest.mark.parametrize(("phi", "a0"), [(3.1, 3.05), (2.5, 2.4), (2.5, 2.2), (3.1, 3.0)])
def test_non_convex_move_cannot_tunnel_through_the_forbidden_wedge(phi: float, a0: float) -> None:
    # from just inside the +phi wall to the mirror point inside the -phi wall: both
    # ends are in the sector, the chord crosses the negative x-axis inside the
    # forbidden wedge. The player is stopped by the +phi wall and slides along it.
    for radius in (0.05, 0.5, 3.0):
        p = radius * unit(np.array([a0]))
        q = radius * unit(np.array([-a0]))
        assert _true_in_sector(p, phi).all() and _true_in_sector(q, phi).all()
        end = slide_in_sector(p, q, phi)
        w = _wall(phi, 0)
        expected = max(float(q[0] @ w), 0.0) * w
        np.testing.assert_allclose(end[0], expected, atol=1e-12)
        assert in_sector(end, phi)


@pytest.mark.parametrize("phi", [2.5, 3.1])
def test_non_convex_moves_inside_the_sector_are_free(phi: float) -> None:
    # crossing a wall line's extension past the apex is legal in a non-convex cone
    rng = np.random.default_rng(3)
    p = rng.uniform(0.5, 3.0, (4000, 1)) * unit(rng.uniform(-phi, phi, 4000))
    q = p + rng.uniform(0.0, 4.0, (4000, 1)) * unit(rng.uniform(-np.pi, np.pi, 4000))
    # keep the moves whose whole chord lies in the sector
    q_in = _true_in_sector(q, phi)
    free = q_in & ~_chord_leaves_sector(p, q, phi)
    # cross-check the exact chord test against dense sampling
    lam = np.linspace(0.0, 1.0, 400)
    chord = p[:, None, :] + lam[None, :, None] * (q - p)[:, None, :]
    assert _true_in_sector(chord[free], phi).all()
    assert free.sum() > 1000
    np.testing.assert_array_equal(slide_in_sector(p[free], q[free], phi), q[free])
    # and every move ends in the sector, no farther than commanded
    end = slide_in_sector(p, q, phi)
    assert in_sector(end, phi, tol=1e-9).all()
    assert (np.linalg.norm(end - p, axis=1) <= np.linalg.norm(q - p, axis=1) + 1e-12).all()
    # moves whose chord leaves the sector do not end at the commanded point
    assert not (slide_in_sector(p[~free], q[~free], phi) == q[~free]).all(axis=1).any()
    for i in np.flatnonzero(~free)[:300]:  # one by one, as the batch-1 envs call it
        one = slide_in_sector(p[i : i + 1], q[i : i + 1], phi)
        assert in_sector(one, phi, tol=1e-9).all()
        assert not (one == q[i]).all()


@pytest.mark.parametrize("phi", CONES, ids=CONE_IDS)
def test_random_slides_never_leave_the_sector(phi: float) -> None:
    rng = np.random.default_rng(4)
    n = 5000
    p = rng.uniform(0.0, 14.0, (n, 1)) * unit(rng.uniform(-phi, phi, n))
    q = p + rng.uniform(0.0, 1.0, (n, 1)) * unit(rng.uniform(-np.pi, np.pi, n))
    end = slide_in_sector(p, q, phi)
    assert in_sector(end, phi, tol=1e-9).all()
    assert (np.linalg.norm(end - p, axis=1) <= np.linalg.norm(q - p, axis=1) + 1e-12).all()


def test_clamp_and_project_to_environment() -> None:
    p = GameParams()
    q = np.array([[20.0, 0.0], [3.0, 1.0], [p.r_out, 0.0]])
    out = clamp_to_disc(q, p.r_out)
    np.testing.assert_allclose(out[0], [p.r_out, 0.0])
    np.testing.assert_array_equal(out[1:], q[1:])
    # a defender pushing out through the corner of wall and arc stays in R_E
    start = (p.r_out - 0.01) * _wall(p.phi, 0)[None]
    end = project_to_environment(start, start + 0.5 * unit(np.array([p.phi + 0.3])), p)
    assert in_environment(end, p).all()


# -------------------------------------------------------- swept circle tests
def _sampled_first(x0: np.ndarray, x1: np.ndarray, r: float, inward: bool, n: int) -> float:
    lam = np.linspace(0.0, 1.0, n)
    pts = x0 + lam[:, None] * (x1 - x0)
    d = np.linalg.norm(pts, axis=1)
    hit = d <= r if inward else d >= r
    return float(lam[np.argmax(hit)]) if hit.any() else math.inf


@pytest.mark.parametrize("inward", [True, False])
def test_segment_circle_crossing_against_dense_sampling(inward: bool) -> None:
    rng = np.random.default_rng(5)
    n = 20001
    step = 1.0 / (n - 1)
    for _ in range(400):
        r = rng.uniform(0.2, 3.0)
        x0 = rng.uniform(-4, 4, 2)
        x1 = x0 + rng.uniform(0.0, 6.0) * unit(rng.uniform(-np.pi, np.pi))
        lam = float(segment_circle_crossing(x0, x1, r, inward))
        ref = _sampled_first(x0, x1, r, inward, n)
        if math.isinf(ref):
            # either no crossing, or a graze shorter than the sampling step
            if not math.isinf(lam):
                assert 0.0 < lam <= 1.0
                assert abs(np.linalg.norm(x0 + lam * (x1 - x0)) - r) < 1e-9
                pts = x0 + np.linspace(0.0, 1.0, n)[:, None] * (x1 - x0)
                d = np.linalg.norm(pts, axis=1)
                gap = (d.min() - r) if inward else (r - d.max())
                assert gap <= np.linalg.norm(x1 - x0) * step
            continue
        assert lam <= ref + 1e-12
        assert lam >= ref - step - 1e-12
        if lam > 0.0:
            assert abs(np.linalg.norm(x0 + lam * (x1 - x0)) - r) < 1e-9


def test_segment_circle_crossing_edge_cases() -> None:
    r = 1.0
    # already inside (entering test) or outside (leaving test) at the start: 0
    assert segment_circle_crossing(np.array([0.5, 0.0]), np.array([2.0, 0.0]), r, True) == 0.0
    assert segment_circle_crossing(np.array([2.0, 0.0]), np.array([0.0, 0.0]), r, False) == 0.0
    # on the circle counts as inside for entering and as outside for leaving
    assert segment_circle_crossing(np.array([1.0, 0.0]), np.array([2.0, 0.0]), r, True) == 0.0
    assert segment_circle_crossing(np.array([1.0, 0.0]), np.array([0.0, 0.0]), r, False) == 0.0
    # a zero-length segment outside / inside
    z = np.array([2.0, 0.0])
    assert math.isinf(segment_circle_crossing(z, z, r, True))
    assert math.isinf(segment_circle_crossing(np.zeros(2), np.zeros(2), r, False))
    # a chord through the disc with both ends outside is caught
    lam = segment_circle_crossing(np.array([-2.0, 0.5]), np.array([2.0, 0.5]), r, True)
    assert lam == pytest.approx((2.0 - math.sqrt(0.75)) / 4.0)
    # passing by outside the disc
    assert math.isinf(segment_circle_crossing(np.array([-2.0, 1.5]), np.array([2.0, 1.5]), r, True))
    # stopping short of the circle
    assert math.isinf(segment_circle_crossing(np.array([3.0, 0.0]), np.array([1.5, 0.0]), r, True))
    # leaving through the far side
    lam = segment_circle_crossing(np.array([0.0, 0.0]), np.array([4.0, 0.0]), r, False)
    assert lam == pytest.approx(0.25)


def test_segment_circle_crossing_broadcasts() -> None:
    rng = np.random.default_rng(6)
    x0 = rng.uniform(-3, 3, (3, 50, 2))
    x1 = rng.uniform(-3, 3, (3, 50, 2))
    radius = np.array([0.5, 1.0, 2.0])[:, None]
    inward = np.array([True, False, True])[:, None]
    lam = segment_circle_crossing(x0, x1, radius, inward)
    assert lam.shape == (3, 50)
    for i in range(3):
        for j in range(50):
            r, inw = float(radius[i, 0]), bool(inward[i, 0])
            assert lam[i, j] == segment_circle_crossing(x0[i, j], x1[i, j], r, inw)


# ---------------------------------------------------------- Apollonius circle
@pytest.mark.parametrize("nu", [0.2, 0.5, 0.85, 0.97])
def test_apollonius_circle_matches_its_definition(nu: float) -> None:
    rng = np.random.default_rng(7)
    xa = rng.uniform(-5, 5, (100, 2))
    xd = rng.uniform(-5, 5, (100, 2))
    centre, radius = apollonius_circle(xa, xd, nu)
    assert centre.shape == (100, 2) and radius.shape == (100,)
    th = np.linspace(-np.pi, np.pi, 64, endpoint=False)
    for f, rel in ((1.0, "eq"), (0.999, "in"), (1.001, "out")):
        x = centre[:, None, :] + f * radius[:, None, None] * unit(th)[None]
        ta = np.linalg.norm(x - xa[:, None, :], axis=-1) / nu  # attacker's time to reach x
        td = np.linalg.norm(x - xd[:, None, :], axis=-1)  # defender's time to reach x
        if rel == "eq":
            np.testing.assert_allclose(ta, td, rtol=1e-9, atol=1e-9)
        elif rel == "in":
            assert (ta < td).all()
        else:
            assert (ta > td).all()
    # random points of the plane: inside the circle iff the attacker is there first
    x = rng.uniform(-30, 30, (100, 500, 2))
    ta = np.linalg.norm(x - xa[:, None, :], axis=-1) / nu
    td = np.linalg.norm(x - xd[:, None, :], axis=-1)
    dist = np.linalg.norm(x - centre[:, None, :], axis=-1)
    clear = np.abs(dist - radius[:, None]) > 1e-6 * (1 + radius[:, None])
    np.testing.assert_array_equal((dist < radius[:, None])[clear], (ta < td)[clear])
    # the attacker is inside its circle, the defender outside
    assert (np.linalg.norm(xa - centre, axis=1) < radius).all()
    assert (np.linalg.norm(xd - centre, axis=1) > radius).all()


@pytest.mark.parametrize("phi", [0.3, np.pi / 3, 2.0, 2.8, 3.1])
def test_moves_from_the_apex_into_the_sector_are_free(phi: float) -> None:
    """A player at the apex (the defender's start) moves freely in every direction
    inside the sector; a regression: non-convex cones used to pin it to the apex."""
    angles = np.linspace(-phi, phi, 41)[1:-1]
    q = 0.05 * np.stack((np.cos(angles), np.sin(angles)), axis=1)
    out = slide_in_sector(np.zeros_like(q), q, phi)
    np.testing.assert_array_equal(out, q)


@pytest.mark.parametrize("phi", [0.05, 0.5, math.pi / 4, math.pi / 3, 1.4, math.pi / 2])
def test_convex_slide_ends_at_the_nearest_point_of_the_sector(phi: float) -> None:
    """In a convex cone sliding along the walls ends at the nearest point of the
    sector: checked against the nearest of 20001 points along each wall ray, for
    moves that end beyond one wall, behind the apex, or inside."""
    rng = np.random.default_rng(11)
    n = 400
    p = rng.uniform(0.0, 3.0, n)[:, None] * unit(rng.uniform(-phi, phi, n))
    q = p + rng.uniform(0.0, 4.0, n)[:, None] * unit(rng.uniform(-np.pi, np.pi, n))
    end = slide_in_sector(p, q, phi)
    s = np.linspace(0.0, 10.0, 20001)  # the rays up to |q| <= 7, every 5e-4
    rays = np.concatenate([s[:, None] * _wall(phi, k) for k in (0, 1)])
    brute = np.linalg.norm(q[:, None, :] - rays[None], axis=-1).min(axis=1)
    inside = _true_in_sector(q, phi)
    assert 0 < inside.sum() < n and (q[~inside] @ _wall(phi, 0) < 0).any()  # all kinds
    np.testing.assert_array_equal(end[inside], q[inside])
    got = np.linalg.norm(q - end, axis=1)
    # the nearest point lies between two samples, at most 2.5e-4 from one of them
    assert (got[~inside] <= brute[~inside] + 1e-12).all()
    assert (got[~inside] >= brute[~inside] - 2.5e-4).all()
    assert in_sector(end, phi, tol=1e-12).all()
    # never farther from the start than the move itself (a projection onto a convex set)
    assert (np.linalg.norm(end - p, axis=1) <= np.linalg.norm(q - p, axis=1) + 1e-12).all()


def test_put_rows_writes_what_fancy_assignment_writes() -> None:
    # the hot loop scatters points through complex views; every other layout (a
    # strided view, float32, a broadcast source) must fall back to plain indexing
    rng = np.random.default_rng(3)
    base = rng.normal(size=(40, 2))
    rows = np.array([0, 3, 7, 39])
    src = rng.normal(size=(4, 2))
    cases = {
        "contiguous": (base.copy(), src),
        "strided destination": (np.repeat(base, 2, axis=0)[::2], src),
        "strided source": (base.copy(), np.repeat(src, 2, axis=0)[::2]),
        "float32 destination": (base.astype(np.float32), src),
        "float32 source": (base.copy(), src.astype(np.float32)),
        "broadcast source": (base.copy(), src[0]),
    }
    for name, (dst, s) in cases.items():
        want = dst.copy()
        want[rows] = s
        put_rows(dst, rows, s)
        np.testing.assert_array_equal(dst, want, err_msg=name)
    # a view writes through to its base, as indexing does
    pos = np.zeros((2, 40, 2))
    put_rows(pos[1], rows, src)
    np.testing.assert_array_equal(pos[1, rows], src)
    assert not pos[0].any()
