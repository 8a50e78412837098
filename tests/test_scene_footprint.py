"""The body footprint's geometry against distances worked by hand and an independent edge-by-edge reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from go2_safety.scene.footprint import footprint_clearance, footprint_corners

L, W = 0.74, 0.37  # Go2 body [m]: half-length 0.37, half-width 0.185


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def _reference(point, pose, length, width) -> float:
    """Signed distance to the polygon through the corners worked by hand: edges' nearest point, sign by the half-planes."""
    x, y, yaw = pose
    fwd, left = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    centre = np.array([x, y])
    corners = [centre + sx * 0.5 * length * fwd + sy * 0.5 * width * left for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
    p = np.asarray(point, float)
    d = min(_segment_distance(p, corners[i], corners[(i + 1) % 4]) for i in range(4))
    inside = abs(np.dot(p - centre, fwd)) <= 0.5 * length and abs(np.dot(p - centre, left)) <= 0.5 * width
    return -d if inside else d


def test_corners_unrotated_and_quarter_turn():
    assert np.allclose(footprint_corners((1.0, 2.0, 0.0), L, W),
                       [(1.37, 2.185), (1.37, 1.815), (0.63, 1.815), (0.63, 2.185)], atol=1e-12)
    # yaw 90 deg: the nose points along +y, the body's left is -x
    assert np.allclose(footprint_corners((1.0, 2.0, math.pi / 2), L, W),
                       [(0.815, 2.37), (1.185, 2.37), (1.185, 1.63), (0.815, 1.63)], atol=1e-12)


def test_point_distances_worked_by_hand():
    pose = (0.0, 0.0, 0.0)
    assert footprint_clearance((1.0, 0.0), 0.0, pose, L, W) == pytest.approx(1.0 - 0.37)        # ahead of the nose
    assert footprint_clearance((0.0, -1.0), 0.0, pose, L, W) == pytest.approx(1.0 - 0.185)      # beside the flank
    assert footprint_clearance((0.37 + 0.3, 0.185 + 0.4), 0.0, pose, L, W) == pytest.approx(0.5)  # 3-4-5 off a corner
    assert footprint_clearance((0.0, 0.0), 0.0, pose, L, W) == pytest.approx(-0.185)            # centre: depth W/2
    assert footprint_clearance((0.3, 0.1), 0.0, pose, L, W) == pytest.approx(-0.07)             # nearer the nose than the flank
    assert footprint_clearance((0.37, 0.0), 0.0, pose, L, W) == pytest.approx(0.0, abs=1e-15)   # on the nose edge


def test_rotated_distances_worked_by_hand():
    # yaw 90 deg about (1, 2): the 3-4-5 corner case, the body's forward now +y and its right +x
    assert footprint_clearance((1.0 + 0.185 + 0.3, 2.0 + 0.37 + 0.4), 0.0, (1.0, 2.0, math.pi / 2), L, W) == pytest.approx(0.5)
    # yaw 45 deg: a point 1 m along the heading is 1 - L/2 from the nose, 1 m across it 1 - W/2 from the flank
    r = math.sqrt(0.5)
    assert footprint_clearance((r, r), 0.0, (0.0, 0.0, math.pi / 4), L, W) == pytest.approx(1.0 - 0.37)
    assert footprint_clearance((-r, r), 0.0, (0.0, 0.0, math.pi / 4), L, W) == pytest.approx(1.0 - 0.185)
    # yaw 180 deg is the same rectangle as yaw 0
    assert footprint_clearance((-1.0, 0.3), 0.0, (0.0, 0.0, math.pi), L, W) == pytest.approx(math.hypot(1 - 0.37, 0.3 - 0.185))


def test_disk_clearance_subtracts_the_radius():
    assert footprint_clearance((1.0, 0.0), 0.11, (0.0, 0.0, 0.0), L, W) == pytest.approx(1.0 - 0.37 - 0.11)
    # ball centre 0.25 m below the body centre: 0.065 m from the flank, a 0.11 m ball overlaps by 0.045 m
    assert footprint_clearance((1.75, 2.5), 0.11, (1.75, 2.75, 0.0), L, W) == pytest.approx(-0.045)


def test_matches_the_edge_by_edge_reference_at_random_poses():
    rng = np.random.default_rng(7)
    for _ in range(400):
        pose = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi))
        point = np.array(pose[:2]) + rng.uniform(-1.0, 1.0, 2)
        assert footprint_clearance(point, 0.0, pose, L, W) == pytest.approx(_reference(point, pose, L, W), abs=1e-12)
        # the corners are the reference polygon's: each is at distance 0
        for c in footprint_corners(pose, L, W):
            assert abs(footprint_clearance(c, 0.0, pose, L, W)) < 1e-12
