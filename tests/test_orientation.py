"""Orientation conventions (cauto_opt.model.orientation): the Z-Y-X Euler angles and the bending of a rotation.

References: the elementary rotations multiplied out one pose at a time (an independent construction), the
round trips, and the batch form against the single-pose form on seeded random poses (inputs printed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cauto_opt.model.orientation import (
    bending_from_rotation,
    euler_zyx_from_rotation,
    rotation_from_bending,
    rotation_from_euler_zyx,
)


def _rx(a):
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def _ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_euler_zyx_equals_the_product_of_elementary_rotations_and_round_trips(seed):
    rng = np.random.default_rng(seed)
    rpy = np.column_stack([rng.uniform(-math.pi, math.pi, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-math.pi, math.pi, 500)])
    print("seed", seed, "first rpy", rpy[0])
    rot = rotation_from_euler_zyx(rpy)
    assert rot.shape == (500, 3, 3)
    for k in range(0, 500, 50):
        r, p, y = rpy[k]
        np.testing.assert_allclose(rot[k], _rz(y) @ _ry(p) @ _rx(r), atol=1e-14)
    np.testing.assert_allclose(euler_zyx_from_rotation(rot), rpy, atol=1e-12)
    # batch (..., 3) shapes: a (2, 250, 3) batch equals the flat one
    np.testing.assert_allclose(rotation_from_euler_zyx(rpy.reshape(2, 250, 3)).reshape(500, 3, 3), rot, atol=0)


@pytest.mark.parametrize("seed", [0, 1])
def test_bending_of_a_rotation_is_the_constant_curvature_decomposition(seed):
    rng = np.random.default_rng(seed)
    q = np.column_stack([rng.uniform(1e-6, 3.0, 400), rng.uniform(-math.pi + 1e-9, math.pi, 400), rng.uniform(-3.0, 3.0, 400)])
    print("seed", seed, "first (theta, phi, dphi)", q[0])
    rot = rotation_from_bending(q)
    for k in range(0, 400, 40):
        th, ph, dph = q[k]
        np.testing.assert_allclose(rot[k], _rz(ph) @ _ry(th) @ _rz(-ph) @ _rz(dph), atol=1e-14)
    np.testing.assert_allclose(bending_from_rotation(rot), q, atol=1e-9)
    # straight: the direction is undefined and reported as 0, the twist is the whole rotation about z
    np.testing.assert_allclose(bending_from_rotation(_rz(0.3)), [0.0, 0.0, 0.3], atol=1e-15)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        bending_from_rotation(np.eye(4))
    with pytest.raises(Exception, match="roll, pitch, yaw"):
        rotation_from_euler_zyx([0.1, 0.2])
