"""The robot description files of the spatial scenario ``panda-wall``: the Franka Emika Panda
(remote robot, from example-robot-data 6.0.0, Apache-2.0) and our 3-DOF haptic arm haptic3
(local robot), as shipped in ``bilateral/scenarios/robots``."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

ROBOTS = files("bilateral").joinpath("scenarios", "robots")
PANDA = str(ROBOTS.joinpath("panda.urdf"))
HAPTIC = str(ROBOTS.joinpath("haptic3.urdf"))
LICENSE = ROBOTS.joinpath("LICENSE-panda.txt")

Q0_PANDA = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
Q_HOME_HAPTIC = np.array([0.0, 0.95, -1.90])
GRAVITY = np.array([0.0, 0.0, -9.81])

# <mass value> of every link of example-robot-data 6.0.0 panda_description/urdf/panda.urdf
SOURCE_PANDA_MASSES = {
    "panda_link0": 0.629769, "panda_link1": 4.970684, "panda_link2": 0.646926,
    "panda_link3": 3.228604, "panda_link4": 3.587895, "panda_link5": 1.225946,
    "panda_link6": 1.666555, "panda_link7": 0.735522, "panda_link8": 0.0,
    "panda_hand": 0.73, "panda_hand_tcp": 0.0, "panda_leftfinger": 0.015, "panda_rightfinger": 0.015,
}
# links that are pure frames (no <inertial>, or an explicit zero one in the source file)
MASSLESS_FRAMES = {"panda_link8", "panda_hand_tcp", "world", "stylus_tip"}


def model(path):
    m = pin.buildModelFromUrdf(path)
    m.gravity.linear = GRAVITY
    return m


def frame_position(m, name, q):
    d = m.createData()
    pin.framesForwardKinematics(m, d, np.asarray(q, dtype=float))
    return d.oMf[m.getFrameId(name)].translation.copy()


def position_jacobian(m, d, frame, q):
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    return pin.getFrameJacobian(m, d, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]


def links(path):
    return ET.parse(path).getroot().findall("link")


# --- Panda -----------------------------------------------------------------------------------

def test_panda_parses_to_7_dof_with_the_datasheet_effort_and_joint_limits():
    m = model(PANDA)
    assert m.nq == m.nv == 7  # the prismatic finger joints are fixed
    assert np.allclose(m.effortLimit, [87, 87, 87, 87, 12, 12, 12])
    assert np.allclose(m.lowerPositionLimit, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    assert np.allclose(m.upperPositionLimit, [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    assert np.allclose(m.velocityLimit, [2.175] * 4 + [2.61] * 3)
    for name in ("panda_hand", "panda_hand_tcp"):
        assert m.existFrame(name)


def test_panda_link_masses_and_total_mass_are_those_of_the_source_file():
    masses = {link.get("name"): float(link.find("inertial/mass").get("value")) for link in links(PANDA)}
    assert masses == SOURCE_PANDA_MASSES
    m = model(PANDA)
    # Pinocchio lumps the fixed base link0 into the universe and the hand and fingers into joint 7
    assert sum(i.mass for i in m.inertias) == pytest.approx(sum(SOURCE_PANDA_MASSES.values()), abs=1e-9)
    assert pin.computeTotalMass(m) == pytest.approx(sum(SOURCE_PANDA_MASSES.values()) - 0.629769, abs=1e-9)


def test_panda_hand_at_q0_is_where_the_scenario_expects_it():
    p = frame_position(model(PANDA), "panda_hand", Q0_PANDA)
    assert np.allclose(p, [0.30702, 0.0, 0.59027], atol=1e-5)


def test_panda_licence_file_is_the_full_apache_2_text_and_the_urdf_names_source_and_changes():
    text = LICENSE.read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text and len(text) > 10000
    head = ET.parse(PANDA).getroot()  # parses
    assert head.get("name") == "panda"
    header = ROBOTS.joinpath("panda.urdf").read_text().split("<robot", 1)[0]
    for needle in ("example-robot-data 6.0.0", "franka_description", "Apache License 2.0",
                   "LICENSE-panda.txt", "Modifications", "fixed"):
        assert needle in header


# --- both URDFs ------------------------------------------------------------------------------

@pytest.mark.parametrize("path", [PANDA, HAPTIC], ids=["panda", "haptic3"])
def test_no_mesh_visual_or_collision_remains_so_nothing_is_needed_at_run_time(path):
    root = ET.parse(path).getroot()  # (the header comment may name the removed elements)
    for tag in ("visual", "collision", "mesh", "geometry"):
        assert root.find(f".//{tag}") is None, tag
    text = Path(path).read_text()
    for needle in ("<mesh", "package://", "file://", ".dae", ".stl"):
        assert needle not in text


@pytest.mark.parametrize("path", [PANDA, HAPTIC], ids=["panda", "haptic3"])
def test_every_link_has_positive_mass_and_a_physical_inertia_except_pure_frames(path):
    for link in links(path):
        name, inertial = link.get("name"), link.find("inertial")
        mass = 0.0 if inertial is None else float(inertial.find("mass").get("value"))
        if name in MASSLESS_FRAMES:
            assert mass == 0.0, name
            continue
        assert mass > 0, name
        a = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
        inertia = np.array([[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]],
                            [a["ixz"], a["iyz"], a["izz"]]])
        eig = np.linalg.eigvalsh(inertia)
        assert eig.min() > 0, name  # positive definite
        assert 2 * eig.max() <= eig.sum() + 1e-12, name  # triangle inequality of principal moments


# --- haptic3 ---------------------------------------------------------------------------------

def test_haptic_is_a_3_dof_arm_with_position_effort_and_velocity_limits_on_every_joint():
    m = model(HAPTIC)
    assert m.nq == m.nv == 3
    assert m.existFrame("stylus_tip") and m.existFrame("world")
    root = ET.parse(HAPTIC).getroot()
    moving = [j for j in root.findall("joint") if j.get("type") != "fixed"]
    assert [j.get("type") for j in moving] == ["revolute"] * 3
    for j in moving:
        limit = j.find("limit")
        assert limit is not None and set(limit.attrib) >= {"lower", "upper", "effort", "velocity"}, j.get("name")
    assert np.all(m.lowerPositionLimit < m.upperPositionLimit)
    assert np.all((m.effortLimit >= 1.0) & (m.effortLimit <= 3.0))  # capstan-driven desktop device
    # joint 1 is the base yaw about world +Z, joints 2 and 3 pitch about parallel horizontal axes
    # (all link frames are world-aligned at q = 0: the mount and joint origins have rpy = 0)
    ax = {j.get("name"): np.array(j.find("axis").get("xyz").split(), float) for j in moving}
    assert np.allclose(ax["yaw"], [0, 0, 1])
    assert np.allclose(ax["shoulder"], ax["elbow"]) and ax["shoulder"][2] == 0
    assert all(o.get("rpy") in (None, "0 0 0") for o in root.iter("origin"))


def test_haptic_effort_limits_exceed_the_sampled_gravity_torque_suprema_by_at_least_30_percent():
    m = model(HAPTIC)
    d = m.createData()
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    rng = np.random.default_rng(0)
    corners = np.array(np.meshgrid(*zip(lo, hi))).reshape(3, -1).T
    samples = np.vstack([rng.uniform(lo, hi, size=(20000, 3)), corners])
    sup = np.max([np.abs(pin.computeGeneralizedGravity(m, d, q)) for q in samples], axis=0)
    assert sup[0] < 1e-12  # the yaw axis is vertical
    assert sup[1] > 0.1  # gravity is really there (masses loaded, gravity -Z)
    assert np.all(m.effortLimit >= 1.3 * sup), (sup, m.effortLimit)


def test_haptic_q_home_is_inside_the_limits_with_the_elbow_clearly_bent_and_not_singular():
    m = model(HAPTIC)
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    assert np.all(lo + 0.2 < Q_HOME_HAPTIC) and np.all(hi - 0.2 > Q_HOME_HAPTIC)
    assert abs(Q_HOME_HAPTIC[2]) > 0.5 and abs(abs(Q_HOME_HAPTIC[2]) - np.pi) > 0.5
    jac = position_jacobian(m, m.createData(), m.getFrameId("stylus_tip"), Q_HOME_HAPTIC)
    assert np.linalg.svd(jac, compute_uv=False).min() > 0.1  # [m], link lengths are 0.21 m


def test_haptic_tip_at_q_home_is_2_to_5_cm_from_the_panda_hand_at_q0_in_the_shared_world_frame():
    hand = frame_position(model(PANDA), "panda_hand", Q0_PANDA)
    tip = frame_position(model(HAPTIC), "stylus_tip", Q_HOME_HAPTIC)
    assert 0.02 <= np.linalg.norm(tip - hand) <= 0.05


def test_haptic_reaches_10_cm_around_the_panda_hand_inside_its_limits_and_away_from_singularities():
    # a 5 x 5 x 5 grid of the cube hand +- 0.1 m (with the points 5 and 10 cm below the hand),
    # each solved by Newton's method from q_home
    m = model(HAPTIC)
    d = m.createData()
    tip = m.getFrameId("stylus_tip")
    hand = frame_position(model(PANDA), "panda_hand", Q0_PANDA)
    g = np.linspace(-0.1, 0.1, 5)
    targets = np.array(np.meshgrid(g, g, g)).reshape(3, -1).T + hand
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    for target in targets:
        q = Q_HOME_HAPTIC.copy()
        for _ in range(50):
            pin.framesForwardKinematics(m, d, q)
            err = target - d.oMf[tip].translation
            if np.linalg.norm(err) < 1e-10:
                break
            q = q + np.linalg.solve(position_jacobian(m, d, tip, q), err)
        assert np.linalg.norm(err) < 1e-9, target
        assert np.all(lo + 0.05 < q) and np.all(q < hi - 0.05), (target, q)
        assert np.linalg.svd(position_jacobian(m, d, tip, q), compute_uv=False).min() > 0.05, (target, q)
