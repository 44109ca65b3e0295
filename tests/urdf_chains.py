"""Serial-chain URDF files written by the tests (not a test module)."""

from __future__ import annotations

#: four joints: unaligned revolute axes, a negative axis, a prismatic joint, tilted placements
#: (type, origin xyz, origin rpy, axis, lower, upper, mass, centre of mass)
ODD_JOINTS = [("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, 1), -2.5, 2.5, 1.2, (0.02, 0.0, 0.1)),
              ("revolute", (0, 0, 0.2), (0.3, -0.2, 0.1), (0, 0.6, 0.8), -1.5, 2.0, 0.9, (0.1, 0.03, 0.0)),
              ("prismatic", (0.25, 0, 0), (0, 0.4, 0), (1, 0, 0), -0.05, 0.15, 0.5, (0.05, 0, 0.02)),
              ("revolute", (0.1, 0.05, 0), (0, 0, 0.7), (0, -1, 0), -2.0, 1.0, 0.4, (0.0, 0.0, 0.1))]


#: (ixx, ixy, ixz, iyy, iyz, izz) [kg m^2] of a link without its own
DEFAULT_INERTIA = (0.01, 0.0, 0.0, 0.01, 0.0, 0.01)


def _link(name, mass, com, inertia=DEFAULT_INERTIA):
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    return (f'<link name="{name}"><inertial><origin xyz="{com[0]} {com[1]} {com[2]}"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial></link>')


def chain_urdf(path, joints, tip=(0.0, 0.0, 0.3)) -> str:
    """A serial chain: ``joints`` = [(type, origin xyz, origin rpy, axis, lower, upper, mass, com[,
    inertia])], the inertia as in :func:`_link` (default :data:`DEFAULT_INERTIA`)."""
    parts = ['<robot name="chain"><link name="base"/>']
    parent = "base"
    for k, spec in enumerate(joints):
        kind, xyz, rpy, axis, lower, upper, mass, com = spec[:8]
        child = f"l{k}"
        parts.append(_link(child, mass, com, spec[8] if len(spec) > 8 else DEFAULT_INERTIA))
        parts.append(f'<joint name="j{k}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                     f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>'
                     f'<axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>'
                     f'<limit lower="{lower}" upper="{upper}" effort="50" velocity="2"/></joint>')
        parent = child
    parts.append('<link name="tip"/>')
    parts.append(f'<joint name="tip_joint" type="fixed"><parent link="{parent}"/><child link="tip"/>'
                 f'<origin xyz="{tip[0]} {tip[1]} {tip[2]}"/></joint></robot>')
    path.write_text("".join(parts))
    return str(path)
