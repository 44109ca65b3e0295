"""URDF files are validated before Pinocchio sees them (issue #8): unparsable or unphysical
inertial data, document type declarations (entities), oversized files and mass matrices that
are not positive definite are refused with errors naming the file, the element, the attribute
and its value -- never a model with a silently zeroed mass, a huge allocation or a crash."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from bilateral.config.scenario import ScenarioError, parse_scenario
from bilateral.model.robots.urdf import MAX_JOINTS, MAX_LINKS, UrdfChain, UrdfError, validate_urdf

DATA = Path(__file__).parents[1] / "data"
ROBOTS = Path(__file__).parents[2] / "src" / "bilateral" / "scenarios" / "robots"
PLANAR2R = (DATA / "planar2r.urdf").read_text()
LINK2_MASS = ('<mass value="0.3"/>\n      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>\n'
              '    </inertial>\n  </link>\n  <joint name="tip"')
LINK2_ORIGIN = '<origin xyz="0.38 0 0" rpy="0 0 0"/>\n      ' + LINK2_MASS


def _variant(tmp_path: Path, old: str, new: str, name: str = "variant.urdf") -> Path:
    """planar2r.urdf with one piece of link2 (the last moving link) replaced."""
    assert PLANAR2R.count(old) == 1
    path = tmp_path / name
    path.write_text(PLANAR2R.replace(old, new))
    return path


def _chain(path: Path) -> UrdfChain:
    return UrdfChain(str(path), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))


@pytest.mark.parametrize("robot,frame", [(ROBOTS / "panda.urdf", "panda_hand"), (ROBOTS / "haptic3.urdf", "stylus_tip"),
                                         (DATA / "planar2r.urdf", "end_effector"),
                                         (DATA / "planar3r.urdf", "end_effector")])
def test_the_shipped_and_test_urdfs_pass_the_validation(robot, frame):
    text, children = validate_urdf(robot)
    assert text == robot.read_text()
    chain = UrdfChain(str(robot), frame)
    assert set(chain.joint_names) <= set(children)


@pytest.mark.parametrize("value", ["0.3 kg", "nan", "abc", "inf", "-inf", "", "1_000", "0x1p-2"])
def test_an_unparsable_or_non_finite_mass_is_refused_naming_the_link_and_the_value(tmp_path, value):
    # urdfdom only prints "mass [...] is not a float" and Pinocchio zeroes the mass; "nan"
    # ended in a 14.9 GiB allocation
    path = _variant(tmp_path, LINK2_MASS, LINK2_MASS.replace('value="0.3"', f'value="{value}"'))
    with pytest.raises(UrdfError, match=re.escape(f"{path}: link 'link2' <inertial> <mass>: value = {value!r}: "
                                                  "expected a finite number [kg]")):
        _chain(path)


def test_a_negative_mass_is_refused(tmp_path):
    path = _variant(tmp_path, LINK2_MASS, LINK2_MASS.replace('value="0.3"', 'value="-0.3"'))
    with pytest.raises(UrdfError, match=r"link 'link2' <inertial> <mass>: value = '-0.3': expected a finite mass >= 0"):
        _chain(path)


def test_a_massless_link_with_an_inertia_is_refused(tmp_path):
    new = LINK2_MASS.replace('value="0.3"', 'value="0"').replace('ixx="0"', 'ixx="1e-3"').replace(
        'iyy="0"', 'iyy="1e-3"').replace('izz="0"', 'izz="1e-3"')
    with pytest.raises(UrdfError, match=r"link 'link2' <inertial>: <mass value = '0'> with <inertia ixx=1e-3.*"
                                        r"expected a positive mass, or a zero inertia for a massless frame"):
        _chain(_variant(tmp_path, LINK2_MASS, new))


@pytest.mark.parametrize("attr,value", [("ixx", "nan"), ("iyz", "0.1 kg m2"), ("izz", "inf")])
def test_a_non_finite_inertia_element_is_refused_naming_it(tmp_path, attr, value):
    path = _variant(tmp_path, LINK2_MASS, LINK2_MASS.replace(f'{attr}="0"', f'{attr}="{value}"'))
    with pytest.raises(UrdfError, match=re.escape(f"link 'link2' <inertial> <inertia>: {attr} = {value!r}: "
                                                  "expected a finite number [kg m^2]")):
        _chain(path)


def test_an_inertia_that_is_not_positive_semidefinite_is_refused(tmp_path):
    # principal moments 1e-3 +- 2e-3: one of them negative
    new = LINK2_MASS.replace('ixx="0"', 'ixx="1e-3"').replace('iyy="0"', 'iyy="1e-3"').replace(
        'izz="0"', 'izz="1e-3"').replace('ixy="0"', 'ixy="2e-3"')
    with pytest.raises(UrdfError, match=r"link 'link2' <inertial> <inertia ixx=1e-3, ixy=2e-3.*principal moments "
                                        r"\[-0.001.*expected a positive semi-definite inertia tensor"):
        _chain(_variant(tmp_path, LINK2_MASS, new))


def test_an_inertia_violating_the_triangle_inequality_is_refused(tmp_path):
    # positive definite, but I_x + I_y < I_z: no mass distribution has these moments
    new = LINK2_MASS.replace('ixx="0"', 'ixx="1e-3"').replace('iyy="0"', 'iyy="1e-3"').replace('izz="0"', 'izz="3e-3"')
    with pytest.raises(UrdfError, match=r"link 'link2' <inertial> <inertia .*izz=3e-3>: principal moments .* violate "
                                        r"the triangle inequality \(0.001 \+ 0.001 < 0.003\)"):
        _chain(_variant(tmp_path, LINK2_MASS, new))


@pytest.mark.parametrize("xyz", ["0.38 0 nan", "0.38 0", "0.38 0 0 0", "0.38 m 0 0"])
def test_a_non_finite_or_malformed_inertial_origin_is_refused(tmp_path, xyz):
    path = _variant(tmp_path, LINK2_ORIGIN, LINK2_ORIGIN.replace('xyz="0.38 0 0"', f'xyz="{xyz}"'))
    with pytest.raises(UrdfError, match=re.escape(f"link 'link2' <inertial> <origin>: xyz = {xyz!r}: expected three "
                                                  "finite numbers [m]")):
        _chain(path)


def test_a_non_finite_joint_origin_or_a_zero_axis_is_refused(tmp_path):
    old = '<origin xyz="0.38 0 0" rpy="0 0 0"/>\n    <axis xyz="0 0 1"/>'
    path = _variant(tmp_path, old, old.replace('rpy="0 0 0"', 'rpy="0 0 inf"'))
    with pytest.raises(UrdfError, match=r"joint 'joint2' <origin>: rpy = '0 0 inf': expected three finite numbers"):
        _chain(path)
    path = _variant(tmp_path, old, old.replace('axis xyz="0 0 1"', 'axis xyz="0 0 0"'))
    with pytest.raises(UrdfError, match=r"joint 'joint2' <axis>: xyz = '0 0 0': expected a non-zero direction"):
        _chain(path)


def test_a_document_type_declaration_is_refused_and_no_entity_is_expanded(tmp_path):
    # "billion laughs": ten levels of ten-fold entity references (10^10 characters if expanded)
    levels = ['<!ENTITY e0 "laugh">'] + [f'<!ENTITY e{i} "{f"&e{i - 1};" * 10}">' for i in range(1, 11)]
    text = PLANAR2R.replace('<robot name="planar2r">', "<!DOCTYPE robot [\n" + "\n".join(levels)
                            + '\n]>\n<robot name="&e10;">')
    path = tmp_path / "laughs.urdf"
    path.write_text(text)
    with pytest.raises(UrdfError, match=r"laughs.urdf: the URDF has a document type declaration \(<!DOCTYPE robot"):
        _chain(path)
    # refused at the declaration (the message names it), nothing expanded
    # an external entity likewise
    path.write_text(PLANAR2R.replace('<robot name="planar2r">',
                                     '<!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n<robot name="&x;">'))
    with pytest.raises(UrdfError, match="document type declaration"):
        _chain(path)


def _fixed_chain(links: int) -> str:
    """A URDF of one revolute joint followed by ``links - 2`` fixed links (``links`` in all)."""
    parts = ['<robot name="long">', '<link name="base"/>',
             ('<joint name="j" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
              '<origin xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')]
    for i in range(1, links):
        parts.append(f'<link name="l{i}"><inertial><origin xyz="0.01 0 0"/><mass value="0.01"/>'
                     '<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial></link>')
        if i + 1 < links:
            parts.append(f'<joint name="f{i}" type="fixed"><parent link="l{i}"/><child link="l{i + 1}"/>'
                         '<origin xyz="0.01 0 0"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


@pytest.mark.slow
def test_a_urdf_with_more_links_than_the_limit_is_refused_before_pinocchio(tmp_path):
    # Pinocchio's parser segfaults on a URDF of 10 000 links
    path = tmp_path / "long.urdf"
    path.write_text(_fixed_chain(10_000))
    with pytest.raises(UrdfError, match=rf"long.urdf: 10000 links and 9999 joints: expected at most {MAX_LINKS} links "
                                        rf"and {MAX_JOINTS} joints"):
        UrdfChain(str(path), "l9999")
    assert MAX_LINKS == 256
    path.write_text(_fixed_chain(MAX_LINKS + 1))
    with pytest.raises(UrdfError, match=f"{MAX_LINKS + 1} links"):
        UrdfChain(str(path), "l1")


def test_a_urdf_with_exactly_the_limit_of_links_loads(tmp_path):
    path = tmp_path / "long.urdf"
    path.write_text(_fixed_chain(MAX_LINKS))
    chain = UrdfChain(str(path), f"l{MAX_LINKS - 1}")
    assert chain.dof == 1


def test_a_moving_joint_with_a_massless_subtree_is_refused_naming_the_joint(tmp_path):
    # link2 without <inertial>: joint2 moves nothing, its column of M is zero
    start = PLANAR2R.index("<link name=\"link2\">")
    end = PLANAR2R.index("</link>", start) + len("</link>")
    path = tmp_path / "massless.urdf"
    path.write_text(PLANAR2R[:start] + '<link name="link2"/>' + PLANAR2R[end:])
    with pytest.raises(UrdfError, match=r"massless.urdf: the joint-space mass matrix M\(q\) is singular "
                                         r"at q = \[.*\] rad: "
                                        r"its column of joint 'joint2' \(child link 'link2'\) degenerates"):
        _chain(path)


def test_a_point_mass_on_its_joints_axis_is_refused_naming_the_joint(tmp_path):
    # link2's point mass at joint2's origin: no inertia about joint2's axis at any q
    path = _variant(tmp_path, LINK2_ORIGIN, LINK2_ORIGIN.replace('xyz="0.38 0 0"', 'xyz="0 0 0"'))
    with pytest.raises(UrdfError,
                       match=r"its column of joint 'joint2' \(child link 'link2'\) degenerates \(LDL\^T pivot"):
        _chain(path)


def _scenario_with_local(urdf: Path, q0=None) -> dict:
    raw = tomllib.loads((DATA / "paper-s1-urdf.toml").read_text())
    raw["local"]["urdf"] = str(urdf)
    if q0 is not None:
        raw["local"]["q0"] = q0
    return raw


def test_the_scenario_loader_names_the_field_of_an_invalid_urdf(tmp_path):
    path = _variant(tmp_path, LINK2_MASS, LINK2_MASS.replace('value="0.3"', 'value="0.3 kg"'))
    with pytest.raises(ScenarioError, match=re.escape(f"local.urdf: {path}: link 'link2' <inertial> <mass>: "
                                                      "value = '0.3 kg'")):
        parse_scenario(_scenario_with_local(path), base_dir=DATA)


PAN_TILT = """<?xml version="1.0"?>
<robot name="pan_tilt">
  <link name="base"/>
  <joint name="pan" type="revolute">
    <parent link="base"/><child link="turret"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="20" velocity="10"/>
  </joint>
  <link name="turret"/>
  <joint name="tilt" type="revolute">
    <parent link="turret"/><child link="arm"/><axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="2.5" effort="20" velocity="10"/>
  </joint>
  <link name="arm">
    <inertial>
      <origin xyz="0 0 0.38"/><mass value="0.3"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="tip" type="fixed"><parent link="arm"/><child link="end_effector"/><origin xyz="0 0 0.38"/></joint>
  <link name="end_effector"/>
</robot>
"""


def test_a_mass_matrix_singular_at_q0_is_refused_naming_the_field_and_the_joint(tmp_path):
    # a point mass on a massless pan-tilt: M = m J^T J, singular only at tilt = 0, where the
    # mass lies on the pan axis (M_pan,pan = m (0.38 sin q_tilt)^2); away from it, e.g. at the
    # sampled configurations, M is positive definite
    path = tmp_path / "pan_tilt.urdf"
    path.write_text(PAN_TILT)
    chain = _chain(path)
    M = chain.terms([0.0, 0.5], [0.0, 0.0])[0]
    assert np.allclose(np.linalg.eigvalsh(M), sorted([0.3 * (0.38 * np.sin(0.5)) ** 2, 0.3 * 0.38**2]), rtol=1e-12)
    with pytest.raises(ScenarioError, match=r"local.q0 = \[0.0, 0.0\]: .*pan_tilt.urdf: the joint-space mass matrix "
                                            r"M\(q\) is singular at q = \[0, 0\] rad: its column of joint 'pan' "
                                            r"\(child link 'turret'\) degenerates"):
        parse_scenario(_scenario_with_local(path, [0.0, 0.0]), base_dir=DATA)
