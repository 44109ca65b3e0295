"""Tests of the manipulability cost of a spatial serial revolute chain
(:func:`bilateral.model.subtask.spatial_manipulability_into`).

The frame Jacobian comes from Pinocchio directly (URDFs written here); the gradient and
Hessian are checked against central finite differences of ``f`` and of the gradient, and the
planar case against the planar-chain implementation :func:`cost_gradient_hessian`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pinocchio = pytest.importorskip("pinocchio")

from bilateral.model.robots.planar import PlanarChain  # noqa: E402
from bilateral.model.subtask import (  # noqa: E402
    SINGULAR_DET,
    SUBTASK_CODES,
    cost_gradient_hessian,
    spatial_manipulability,
    spatial_manipulability_into,
    spatial_manipulability_work_size,
)

DATA = Path(__file__).parents[1] / "data"
GAIN = 1.7
H = 1e-6  # central-difference step [rad]
RTOL = 1e-6

# (origin xyz, origin rpy, axis) of each joint: varied axes (z, y, z, y, z, y, x, two of
# them unaligned), nonzero offsets in all directions and rotated joint frames
GENERIC_7R = [
    ((0.0, 0.0, 0.33), (0.0, 0.0, 0.0), (0, 0, 1)),
    ((0.02, 0.0, 0.0), (0.1, -0.2, 0.3), (0, 1, 0)),
    ((0.0, -0.03, 0.32), (0.0, 0.0, 0.0), (0, 0, 1)),
    ((0.08, 0.0, 0.01), (-0.3, 0.0, 0.2), (0, 1, 0)),
    ((-0.08, 0.05, 0.38), (0.0, 0.4, 0.0), (0.2, 0.1, 0.97)),
    ((0.0, 0.0, 0.02), (0.5, 0.0, -0.1), (0, 1, 0)),
    ((0.09, 0.01, 0.0), (0.0, 0.0, 0.7), (1.0, 0.3, -0.2)),
]
TIP_GENERIC = (0.03, -0.02, 0.11)

# all offsets along z and aligned axes: fully stretched (singular) at q = 0
STRETCHED_7R = [((0.0, 0.0, 0.3), (0.0, 0.0, 0.0), ax) for ax in
                [(0, 0, 1), (0, 1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, 1, 0), (1, 0, 0)]]
TIP_STRETCHED = (0.0, 0.0, 0.1)


def _write_chain_urdf(path: Path, joints, tip) -> Path:
    parts = ['<?xml version="1.0"?>', '<robot name="chain">', '  <link name="base"/>']
    parent = "base"
    for n, (xyz, rpy, axis) in enumerate(joints, start=1):
        child = f"link{n}"
        parts += [
            f'  <joint name="joint{n}" type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>',
            f'    <origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>',
            f'    <axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>',
            '    <limit lower="-3.14159265" upper="3.14159265" effort="50" velocity="5"/>',
            "  </joint>",
            f'  <link name="{child}">',
            "    <inertial>",
            f'      <origin xyz="0.01 0.02 {0.05 + 0.01 * n}" rpy="0 0 0"/>',
            f'      <mass value="{1.0 + 0.2 * n}"/>',
            '      <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0" izz="0.01"/>',
            "    </inertial>",
            "  </link>",
        ]
        parent = child
    parts += [
        '  <joint name="tip" type="fixed">',
        f'    <parent link="{parent}"/>',
        '    <child link="end_effector"/>',
        f'    <origin xyz="{tip[0]} {tip[1]} {tip[2]}" rpy="0 0 0"/>',
        "  </joint>",
        '  <link name="end_effector"/>',
        "</robot>",
    ]
    path.write_text("\n".join(parts) + "\n")
    return path


class FrameJacobian:
    """``J6(q)`` of frame ``end_effector`` (LOCAL_WORLD_ALIGNED) of a URDF via Pinocchio."""

    def __init__(self, path: Path):
        self.model = pinocchio.buildModelFromUrdf(str(path))
        self.data = self.model.createData()
        self.fid = self.model.getFrameId("end_effector")
        assert self.model.nq == self.model.nv

    def __call__(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        pinocchio.computeJointJacobians(self.model, self.data, q)
        pinocchio.updateFramePlacements(self.model, self.data)
        return np.array(pinocchio.getFrameJacobian(
            self.model, self.data, self.fid, pinocchio.ReferenceFrame.LOCAL_WORLD_ALIGNED))


@pytest.fixture(scope="module")
def generic7(tmp_path_factory):
    return FrameJacobian(_write_chain_urdf(tmp_path_factory.mktemp("urdf") / "generic7.urdf", GENERIC_7R, TIP_GENERIC))


@pytest.fixture(scope="module")
def stretched7(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "stretched7.urdf"
    return FrameJacobian(_write_chain_urdf(path, STRETCHED_7R, TIP_STRETCHED))


@pytest.fixture(scope="module")
def planar3():
    return FrameJacobian(DATA / "planar3r.urdf")


def _cost(jac, q, rows, gain=GAIN):
    return spatial_manipulability(gain, jac(q), rows)


def _random_poses(jac, rows, n, seed, min_det=1e-4):
    """``n`` random poses whose ``det(J J^T)`` exceeds ``min_det`` (away from singularities)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(-math.pi, math.pi, jac.model.nq)
        J = jac(q)[rows]
        if np.linalg.det(J @ J.T) > min_det:
            out.append(q)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("rows", [[0, 1, 2], [0, 2]], ids=["z3", "z2-xz"])
def test_gradient_matches_central_differences_of_cost_on_spatial_7r(generic7, rows):
    for q in _random_poses(generic7, rows, 8, seed=1):
        f, grad, _ = _cost(generic7, q, rows)
        fd = np.empty(q.size)
        for k in range(q.size):
            e = np.zeros(q.size)
            e[k] = H
            fd[k] = (_cost(generic7, q + e, rows)[0] - _cost(generic7, q - e, rows)[0]) / (2 * H)
        assert f < 0.0
        np.testing.assert_allclose(grad, fd, rtol=RTOL, atol=RTOL * np.abs(fd).max())


@pytest.mark.slow
@pytest.mark.parametrize("rows", [[0, 1, 2], [0, 2]], ids=["z3", "z2-xz"])
def test_hessian_matches_central_differences_of_gradient_on_spatial_7r(generic7, rows):
    for q in _random_poses(generic7, rows, 8, seed=2):
        _, _, hess = _cost(generic7, q, rows)
        fd = np.empty((q.size, q.size))
        for k in range(q.size):
            e = np.zeros(q.size)
            e[k] = H
            fd[:, k] = (_cost(generic7, q + e, rows)[1] - _cost(generic7, q - e, rows)[1]) / (2 * H)
        np.testing.assert_allclose(hess, fd, rtol=RTOL, atol=RTOL * np.abs(fd).max())


@pytest.mark.parametrize("rows", [[0, 1, 2], [0, 2], [1, 0]], ids=["z3", "z2-xz", "z2-yx"])
def test_cost_is_minus_gain_sqrt_det_and_hessian_symmetric(generic7, rows):
    for q in _random_poses(generic7, rows, 5, seed=3):
        J6 = generic7(q)
        J = J6[rows]
        f, grad, hess = spatial_manipulability(GAIN, J6, rows)
        assert f == pytest.approx(-GAIN * math.sqrt(np.linalg.det(J @ J.T)), rel=1e-12)
        np.testing.assert_array_equal(hess, hess.T)
        assert np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))


def test_into_form_matches_wrapper_and_accepts_fortran_order(generic7):
    rows = np.array([0, 1, 2], dtype=np.int64)
    q = _random_poses(generic7, rows, 1, seed=4)[0]
    J6 = generic7(q)
    f, grad, hess = spatial_manipulability(GAIN, J6, rows)
    m = q.size
    g2 = np.full(m, np.nan)
    h2 = np.full((m, m), np.nan)
    work = np.full(spatial_manipulability_work_size(m, 3), np.nan)  # scratch need not be clean
    f2 = spatial_manipulability_into(GAIN, np.asfortranarray(J6), rows, g2, h2, work)
    assert f2 == f
    np.testing.assert_allclose(g2, grad, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(h2, hess, rtol=1e-13, atol=1e-14)
    with pytest.raises(ValueError):
        spatial_manipulability_into(GAIN, J6, rows, g2, h2, np.empty(10))
    with pytest.raises(ValueError):
        spatial_manipulability(GAIN, J6, [0, 0])


def test_planar_3r_spatial_equals_planar_cost_gradient_hessian(planar3):
    chain = PlanarChain((0.38,) * 3, (0.3,) * 3, 9.81)
    m = chain.dof
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, m)
        J = chain.terms(q, np.zeros(m))[4]
        if np.linalg.det(J @ J.T) < 1e-3:
            continue
        J6 = planar3(q)
        np.testing.assert_allclose(J6[[0, 1]], J, atol=1e-14)
        grad = np.empty(m)
        hess = np.empty((m, m))
        f = cost_gradient_hessian(SUBTASK_CODES["manipulability"], np.zeros((m, m)), np.zeros(m), GAIN,
                                  chain.geometry, np.ascontiguousarray(q), J, grad, hess)
        fs, gs, hs = spatial_manipulability(GAIN, J6, [0, 1])
        assert abs(fs - f) <= 1e-12
        np.testing.assert_allclose(gs, grad, rtol=0, atol=1e-12)
        np.testing.assert_allclose(hs, hess, rtol=0, atol=1e-12)


def test_gradient_and_hessian_zero_at_stretched_planar_arm(planar3):
    J6 = planar3(np.zeros(3))
    f, grad, hess = spatial_manipulability(GAIN, J6, [0, 1])
    assert np.isfinite(f) and abs(f) <= GAIN * math.sqrt(SINGULAR_DET)
    np.testing.assert_array_equal(grad, np.zeros(3))
    np.testing.assert_array_equal(hess, np.zeros((3, 3)))


@pytest.mark.parametrize("rows", [[0, 1, 2], [0, 2]], ids=["z3", "z2-xz"])
def test_gradient_and_hessian_zero_at_stretched_spatial_7r(stretched7, rows):
    J6 = stretched7(np.zeros(7))
    J = J6[rows]
    assert np.linalg.det(J @ J.T) <= SINGULAR_DET  # stretched: a singular configuration
    f, grad, hess = spatial_manipulability(GAIN, J6, rows)
    assert np.isfinite(f) and abs(f) <= GAIN * math.sqrt(SINGULAR_DET)
    np.testing.assert_array_equal(grad, np.zeros(7))
    np.testing.assert_array_equal(hess, np.zeros((7, 7)))
    # and finite, nonzero just off the singularity
    f, grad, hess = spatial_manipulability(GAIN, stretched7(np.full(7, 0.3)), rows)
    assert f < 0.0 and np.all(np.isfinite(grad)) and np.all(np.isfinite(hess)) and np.any(grad != 0.0)
