"""Manipulators from a URDF file through Pinocchio, behind the same small robot interface as
:class:`bilateral.model.robots.planar.PlanarChain`: ``dof``, ``task_dim`` and
``terms(q, qd) -> M, C, G, X, J, Jdot``.

* ``M``: ``pinocchio.crba`` (upper triangle, symmetrised here);
* ``C``: ``pinocchio.computeCoriolisMatrix`` (the Christoffel-symbol matrix, so ``Mdot - 2C`` is
  skew-symmetric);
* ``G``: ``pinocchio.computeGeneralizedGravity`` with the model's gravity vector;
* ``X, J, Jdot``: the position of the end-effector frame and the linear rows of its frame
  Jacobian and Jacobian time variation in the world-aligned frame
  (``LOCAL_WORLD_ALIGNED``), restricted to the task axes.

Model and Data, as in Pinocchio: a :class:`UrdfChain` holds the immutable ``pinocchio.Model``
(the robot description; it may be shared, e.g. by both robots of a scenario, and cached); every
computation makes its own ``pinocchio.Data`` (:meth:`UrdfChain.create_data`), never shared
between two robots or two runs. The per-step path :meth:`UrdfChain.raw_terms` takes its Data
explicitly; the convenience methods take an optional ``data=`` and otherwise use a fresh one.

The file is validated here before Pinocchio sees it (:func:`validate_urdf`): the XML is parsed
by expat with any document type declaration refused (so no entity is ever defined or expanded),
at most :data:`MAX_LINKS` links and :data:`MAX_JOINTS` joints (Pinocchio's parser crashes on
files of thousands of links), every ``<inertial>`` and joint number finite and physical. The
model is then built from the validated bytes, and its mass matrix is checked to be positive
definite at sampled configurations (:meth:`UrdfChain.check_mass_matrix`).

Requires the optional dependency ``pin`` (``pip install 'bilateral[urdf]'``).
"""

from __future__ import annotations

import functools
import hashlib
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.parsers import expat

import numpy as np

__all__ = ["MAX_JOINTS", "MAX_LINKS", "UrdfChain", "UrdfError", "validate_urdf"]

AXES = {"x": 0, "y": 1, "z": 2}

#: largest number of ``<link>`` elements accepted in a URDF (Pinocchio's parser segfaults on
#: files of some thousands of links; serial arms have tens)
MAX_LINKS = 256
#: largest number of ``<joint>`` elements accepted in a URDF
MAX_JOINTS = 256
#: relative tolerance of the inertia checks (principal moments >= 0, triangle inequalities),
#: times the trace of the inertia tensor: room for the rounding of printed URDF values
INERTIA_RTOL = 1e-6
#: an LDL^T pivot of ``M(q)`` at or below this fraction of ``max_i M_ii`` is degenerate
MASS_MATRIX_RTOL = 1e-12
#: seeded uniform samples inside the joint limits at which ``M(q)`` must be positive definite
#: (besides the middle of the limits)
MASS_MATRIX_SAMPLES = 16
#: joint limits beyond this magnitude are "unbounded"; such joints are sampled in [-pi, pi]
UNBOUNDED = 1e10

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


class UrdfError(ValueError):
    """A URDF that cannot be used; the message names the file and the element.

    ``argument`` names the :class:`UrdfChain` argument at fault (``"urdf"``, ``"end_effector"``,
    ``"task_axes"``), so a scenario loader can name its own field (``local.urdf``).
    """

    def __init__(self, message: str, argument: str = "urdf") -> None:
        super().__init__(message)
        self.argument = argument


# ----------------------------------------------------------------------------- validation
def _parse_xml(data: bytes, file: str) -> ET.Element:
    """The element tree of ``data``, parsed by expat with any ``<!DOCTYPE>`` refused: no
    entity can be declared, hence none expanded (internal or external); URDFs need none."""
    builder = ET.TreeBuilder()
    parser = expat.ParserCreate()

    def refuse_doctype(name, *_):
        raise UrdfError(f"{file}: the URDF has a document type declaration (<!DOCTYPE {name} ...>): "
                        "expected none (entity declarations are not accepted in URDF files)")

    parser.StartDoctypeDeclHandler = refuse_doctype
    parser.StartElementHandler = lambda tag, attrs: builder.start(tag, attrs)
    parser.EndElementHandler = lambda tag: builder.end(tag)
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise UrdfError(f"{file}: the URDF does not parse: {exc}") from None
    return builder.close()


def _number(text, file: str, where: str, attr: str, unit: str) -> float:
    """A finite decimal number (``"0.3"``, ``"-1e-3"``; not ``"0.3 kg"``, ``"nan"``, ``"inf"``)."""
    if text is None:
        raise UrdfError(f"{file}: {where}: no {attr} attribute: expected a finite number [{unit}]")
    s = text.strip()
    if not _NUMBER.fullmatch(s) or not math.isfinite(float(s)):
        raise UrdfError(f"{file}: {where}: {attr} = {text!r}: expected a finite number [{unit}]")
    return float(s)


def _triple(elem: ET.Element, attr: str, file: str, where: str, unit: str, default: str | None) -> np.ndarray:
    """Three finite numbers separated by white space (an ``xyz``/``rpy`` attribute)."""
    text = elem.get(attr, default)
    if text is None:
        raise UrdfError(f"{file}: {where}: no {attr} attribute: expected three finite numbers [{unit}]")
    parts = text.split()
    if len(parts) != 3 or not all(_NUMBER.fullmatch(p) and math.isfinite(float(p)) for p in parts):
        raise UrdfError(f"{file}: {where}: {attr} = {text!r}: expected three finite numbers [{unit}]")
    return np.array([float(p) for p in parts])


def _check_origin(parent: ET.Element, file: str, where: str) -> None:
    origin = parent.find("origin")
    if origin is not None:
        _triple(origin, "xyz", file, f"{where} <origin>", "m", "0 0 0")
        _triple(origin, "rpy", file, f"{where} <origin>", "rad", "0 0 0")


def _check_inertial(link: ET.Element, file: str) -> None:
    """``<mass value>`` finite and >= 0, ``<inertia>`` finite, positive semi-definite and
    satisfying the triangle inequalities of its principal moments (a zero mass only with a
    zero inertia: a massless frame), ``<origin>`` finite."""
    name = link.get("name")
    inertial = link.find("inertial")
    if inertial is None:
        return  # a frame without inertia (Pinocchio gives it zero mass)
    where = f"link {name!r} <inertial>"
    _check_origin(inertial, file, where)
    mass_el = inertial.find("mass")
    if mass_el is None:
        raise UrdfError(f"{file}: {where}: no <mass value>: expected a finite mass >= 0 [kg]")
    mass = _number(mass_el.get("value"), file, f"{where} <mass>", "value", "kg")
    if mass < 0:
        raise UrdfError(f"{file}: {where} <mass>: value = {mass_el.get('value')!r}: expected a finite mass >= 0 [kg]")
    inertia_el = inertial.find("inertia")
    if inertia_el is None:
        raise UrdfError(f"{file}: {where}: no <inertia ixx ixy ixz iyy iyz izz>: expected the inertia tensor "
                        "about the centre of mass [kg m^2]")
    c = {k: _number(inertia_el.get(k), file, f"{where} <inertia>", k, "kg m^2")
         for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    inertia = np.array([[c["ixx"], c["ixy"], c["ixz"]], [c["ixy"], c["iyy"], c["iyz"]],
                        [c["ixz"], c["iyz"], c["izz"]]])
    values = ", ".join(f"{k}={inertia_el.get(k)}" for k in c)
    lam = np.linalg.eigvalsh(inertia)  # ascending principal moments
    tol = INERTIA_RTOL * max(abs(float(np.trace(inertia))), 1e-300)
    if lam[0] < -tol:
        raise UrdfError(f"{file}: {where} <inertia {values}>: principal moments {lam.tolist()} kg m^2: expected "
                        "a positive semi-definite inertia tensor (moments >= 0)")
    if lam[0] + lam[1] < lam[2] - tol:
        raise UrdfError(f"{file}: {where} <inertia {values}>: principal moments {lam.tolist()} kg m^2 violate "
                        f"the triangle inequality ({lam[0]:.6g} + {lam[1]:.6g} < {lam[2]:.6g}): no rigid body has "
                        "this inertia")
    if mass == 0 and np.any(inertia != 0):
        raise UrdfError(f"{file}: {where}: <mass value = {mass_el.get('value')!r}> with <inertia {values}>: "
                        "expected a positive mass, or a zero inertia for a massless frame")


def _check_joint(joint: ET.Element, file: str) -> None:
    """``<origin>``, ``<axis xyz>`` (finite, non-zero) and ``<limit>`` numbers finite."""
    where = f"joint {joint.get('name')!r}"
    _check_origin(joint, file, where)
    axis = joint.find("axis")
    if axis is not None:
        xyz = _triple(axis, "xyz", file, f"{where} <axis>", "unit vector", "1 0 0")
        if not np.linalg.norm(xyz) > 0:
            raise UrdfError(f"{file}: {where} <axis>: xyz = {axis.get('xyz')!r}: expected a non-zero direction")
    limit = joint.find("limit")
    if limit is not None:
        for attr, unit in (("lower", "rad or m"), ("upper", "rad or m"), ("effort", "N m or N"),
                           ("velocity", "rad/s or m/s")):
            if limit.get(attr) is not None:
                _number(limit.get(attr), file, f"{where} <limit>", attr, unit)


def validate_urdf(path) -> tuple[str, dict[str, str]]:
    """Read and check a URDF before Pinocchio parses it.

    Checks: the file parses as XML with no document type declaration (no entities); the root is
    ``<robot>``; at most :data:`MAX_LINKS` links and :data:`MAX_JOINTS` joints; every link's
    ``<inertial>`` has a finite ``<mass value>`` >= 0 [kg] (zero only with a zero inertia, a
    massless frame), a finite ``<inertia>`` [kg m^2] that is positive semi-definite and whose
    principal moments satisfy the triangle inequalities ``I_a + I_b >= I_c`` (tolerance
    :data:`INERTIA_RTOL` times the trace), a finite ``<origin xyz rpy>`` [m], [rad]; every joint's
    ``<origin>``, ``<axis>`` (non-zero) and ``<limit>`` numbers are finite.

    Parameters
    ----------
    path : str or Path
        The URDF file.

    Returns
    -------
    text : str
        The file's text, to be given to Pinocchio (the bytes that were checked).
    child_links : dict of str to str
        The child link of every joint, by joint name.

    Raises
    ------
    UrdfError
        Naming the file, the link or joint, the attribute and its value.
    """
    file = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise UrdfError(f"{file}: cannot read the URDF: {exc.strerror}") from None
    root = _parse_xml(data, file)
    if root.tag != "robot":
        raise UrdfError(f"{file}: the root element is <{root.tag}>: expected <robot>")
    links, joints = root.findall("link"), root.findall("joint")
    if len(links) > MAX_LINKS or len(joints) > MAX_JOINTS:
        raise UrdfError(f"{file}: {len(links)} links and {len(joints)} joints: expected at most {MAX_LINKS} links "
                        f"and {MAX_JOINTS} joints (bilateral.model.robots.urdf.MAX_LINKS, MAX_JOINTS)")
    for link in links:
        _check_inertial(link, file)
    children: dict[str, str] = {}
    for joint in joints:
        _check_joint(joint, file)
        child = joint.find("child")
        children[joint.get("name", "")] = (child.get("link") if child is not None else None) or "?"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UrdfError(f"{file}: the URDF is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return text.removeprefix("\ufeff"), children


def _ldl_pivots(M: np.ndarray) -> np.ndarray:
    """The pivots ``d_k`` of ``M = L D L^T`` (no pivoting): ``d_k`` is the part of ``M_kk`` not
    explained by the joints before ``k``. All positive iff ``M`` is positive definite."""
    A = np.array(M, dtype=float)
    n = A.shape[0]
    d = np.empty(n)
    for k in range(n):
        d[k] = A[k, k]
        if not d[k] > 0:
            d[k + 1:] = np.nan
            break
        lcol = A[k + 1:, k] / d[k]
        A[k + 1:, k + 1:] -= np.outer(lcol, A[k, k + 1:])
    return d


# ----------------------------------------------------------------------------- the model
@dataclass(frozen=True)
class UrdfChain:
    """A serial manipulator loaded from a URDF: the model only (a ``pinocchio.Model``, never
    changed after construction); state and Pinocchio ``Data`` are passed in.

    Two chains compare equal (and hash alike) when they describe the same robot: same file path
    and bytes (``source_sha256``), end-effector frame, task axes and gravity.

    Parameters
    ----------
    urdf : str
        Path of the URDF file (validated by :func:`validate_urdf`).
    end_effector : str
        Name of the frame whose position is the task-space point ``X``.
    task_axes : tuple of str
        World axes of the task space, e.g. ``("x", "y")`` or ``("x", "y", "z")``.
    gravity : tuple of float
        Gravity vector in the world frame [m/s^2], e.g. ``(0, 0, -9.81)``.

    Raises
    ------
    UrdfError
        An unreadable or invalid file (see :func:`validate_urdf`), an unknown frame, bad task
        axes, joints other than revolute/prismatic, or a mass matrix that is not positive
        definite at the middle of the joint limits or at :data:`MASS_MATRIX_SAMPLES` seeded
        configurations inside them.
    """

    urdf: str
    end_effector: str
    task_axes: tuple[str, ...] = ("x", "y", "z")
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    # derived from the inputs once, in __post_init__, and never changed (the description itself)
    source_sha256: str = field(init=False, repr=False)
    _model: Any = field(init=False, repr=False, compare=False)  # pinocchio.Model
    _frame: int = field(init=False, repr=False, compare=False)
    _rows: np.ndarray = field(init=False, repr=False, compare=False)
    _child_links: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            import pinocchio as pin
        except ImportError as exc:  # pragma: no cover - pin is a test dependency
            raise UrdfError("URDF models need Pinocchio: pip install 'bilateral[urdf]'") from exc
        path = Path(self.urdf)
        if not path.is_file():
            raise UrdfError(f"{self.urdf}: no such URDF file")
        bad = [a for a in self.task_axes if a not in AXES]
        if bad or not self.task_axes or len(set(self.task_axes)) != len(self.task_axes):
            raise UrdfError(f"task_axes = {list(self.task_axes)}: expected distinct axes among 'x', 'y', 'z'",
                            "task_axes")
        text, children = validate_urdf(path)
        try:
            model = pin.buildModelFromXML(text)
        except (RuntimeError, ValueError) as exc:
            raise UrdfError(f"{self.urdf}: the URDF does not parse: {exc}") from None
        if model.nq != model.nv:
            raise UrdfError(f"{self.urdf}: only revolute/prismatic chains are supported (nq = {model.nq} != "
                            f"nv = {model.nv}: continuous or floating joints)")
        if not model.existFrame(self.end_effector):
            names = ", ".join(f.name for f in model.frames)
            raise UrdfError(f"{self.urdf}: no frame {self.end_effector!r} (frames: {names})", "end_effector")
        model.gravity.linear = np.asarray(self.gravity, dtype=float)
        rows = np.array([AXES[a] for a in self.task_axes])
        rows.flags.writeable = False
        object.__setattr__(self, "source_sha256", hashlib.sha256(text.encode("utf-8")).hexdigest())
        object.__setattr__(self, "_model", model)
        object.__setattr__(self, "_frame", model.getFrameId(self.end_effector))
        object.__setattr__(self, "_rows", rows)
        object.__setattr__(self, "_child_links",
                           tuple(children.get(model.names[j], "?") for j in range(1, model.njoints)))
        self._check_sampled_mass_matrices()

    # -- description -------------------------------------------------------------------
    @property
    def dof(self) -> int:
        """Number of joints."""
        return int(self._model.nv)

    @property
    def task_dim(self) -> int:
        """Dimension of the task space (the number of task axes)."""
        return len(self.task_axes)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the moving joints, base to tip (the order of ``q``)."""
        return tuple(self._model.names[j] for j in range(1, self._model.njoints))

    @property
    def effort_limits(self) -> np.ndarray:
        """The URDF's ``<limit effort>`` per joint [N m]."""
        return np.array(self._model.effortLimit, dtype=float)

    @property
    def velocity_limits(self) -> np.ndarray:
        """The URDF's ``<limit velocity>`` per joint [rad/s]."""
        return np.array(self._model.velocityLimit, dtype=float)

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The URDF's joint limits ``(lower, upper)`` [rad]."""
        return np.array(self._model.lowerPositionLimit), np.array(self._model.upperPositionLimit)

    @property
    def task_rows(self) -> np.ndarray:
        """Indices of the task axes among the world axes (x, y, z) = (0, 1, 2)."""
        return self._rows.copy()

    def create_data(self):
        """A new ``pinocchio.Data`` of this model: the buffers of one computation (one robot in
        one run); never share one between two robots or two runs."""
        return self._model.createData()

    def _data(self, data):
        return self._model.createData() if data is None else data

    # -- mass matrix check -------------------------------------------------------------
    def _sample_box(self) -> tuple[np.ndarray, np.ndarray]:
        lower, upper = self.position_limits
        unbounded = ~(np.isfinite(lower) & np.isfinite(upper) & (np.abs(lower) < UNBOUNDED)
                      & (np.abs(upper) < UNBOUNDED) & (lower < upper))
        return np.where(unbounded, -math.pi, lower), np.where(unbounded, math.pi, upper)

    def _check_sampled_mass_matrices(self) -> None:
        lo, hi = self._sample_box()
        rng = np.random.default_rng(0)
        data = self.create_data()
        for q in (0.5 * (lo + hi), *rng.uniform(lo, hi, (MASS_MATRIX_SAMPLES, lo.size))):
            self.check_mass_matrix(q, data=data)

    def check_mass_matrix(self, q, *, data=None) -> None:
        """Raise :class:`UrdfError` unless ``M(q)`` is finite and positive definite.

        Degeneracy is judged on the pivots ``d_k`` of ``M = L D L^T`` (joints in URDF order):
        ``d_k <= MASS_MATRIX_RTOL * max_i M_ii`` means the bodies moved by joint ``k`` have no
        inertia about (along) its axis beyond what the joints before it already move, e.g. a
        massless subtree or a point mass on the joint's axis. The error names that joint and its
        child link.

        Parameters
        ----------
        q : (dof,) array_like
            Joint configuration [rad].
        data : pinocchio.Data, optional
            Buffers to use (default: a fresh one).
        """
        import pinocchio as pin

        q = np.ascontiguousarray(q, dtype=float)
        Mu = pin.crba(self._model, self._data(data), q)
        M = np.triu(Mu) + np.triu(Mu, 1).T
        qs = "[" + ", ".join(f"{v:.6g}" for v in q) + "]"
        if not np.all(np.isfinite(M)):
            raise UrdfError(f"{self.urdf}: the joint-space mass matrix M(q) is not finite at q = {qs} rad")
        d = _ldl_pivots(M)
        tol = MASS_MATRIX_RTOL * max(float(np.max(np.diag(M))), 0.0)
        bad = np.flatnonzero(~(d > tol))
        if bad.size:
            k = int(bad[0])
            raise UrdfError(
                f"{self.urdf}: the joint-space mass matrix M(q) is singular at q = {qs} rad: its column of joint "
                f"{self.joint_names[k]!r} (child link {self._child_links[k]!r}) degenerates (LDL^T pivot "
                f"{d[k]:.3g} <= {tol:.3g} kg m^2): the links that joint moves carry no inertia about its axis "
                "beyond what the joints before it move (massless links, or point masses on the axis)")

    # -- the per-step path --------------------------------------------------------------
    def raw_terms(self, data, q, qd):
        """Pinocchio's buffers at ``(q, qd)`` in ``data``, without copies (overwritten by the
        next call with that ``data``): ``(M_upper, C, G, X3, J6, Jdot6)`` -- the upper triangle
        of ``M`` [kg m^2] (``crba``), the Coriolis matrix [kg m^2/s], gravity torques [N m], the
        end-effector position in the world [m] and the 6 x n frame Jacobian and its time
        variation (linear rows 0-2, angular rows 3-5, world aligned), from Pinocchio: the
        test oracle of the core's own tree dynamics; each computation gets its own ``data``
        (:meth:`create_data`)."""
        import pinocchio as pin

        model, frame = self._model, self._frame
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, qd)
        pin.computeGeneralizedGravity(model, data, q)
        pin.computeJointJacobiansTimeVariation(model, data, q, qd)  # also kinematics and joint Jacobians
        rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        J6 = pin.getFrameJacobian(model, data, frame, rf)  # also places the frame (data.oMf[frame])
        return (data.M, data.C, data.g, data.oMf[frame].translation, J6,
                pin.getFrameJacobianTimeVariation(model, data, frame, rf))

    # -- convenience (copies; a fresh Data per call unless one is given) ------------------
    def gravity_torque(self, q, *, data=None) -> np.ndarray:
        """``g(q)`` [N m] (eq. 1)."""
        import pinocchio as pin

        return pin.computeGeneralizedGravity(self._model, self._data(data), np.asarray(q, dtype=float)).copy()

    def spatial_jacobian(self, q, *, data=None) -> np.ndarray:
        """The 6 x n world-aligned frame Jacobian of the end-effector (linear rows first) [m/rad], [1]."""
        import pinocchio as pin

        model, data = self._model, self._data(data)
        pin.computeJointJacobians(model, data, np.asarray(q, dtype=float))
        pin.updateFramePlacements(model, data)
        return pin.getFrameJacobian(model, data, self._frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).copy()

    def jacobian(self, q, *, data=None) -> np.ndarray:
        """Task-space Jacobian ``J(q)`` (task_dim x n) [m/rad]."""
        return self.spatial_jacobian(q, data=data)[self._rows]

    def point_state(self, q, qd, *, data=None) -> tuple[np.ndarray, np.ndarray]:
        """World position [m] and linear velocity [m/s] of the end-effector point."""
        import pinocchio as pin

        model, data = self._model, self._data(data)
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float), np.asarray(qd, dtype=float))
        pin.updateFramePlacement(model, data, self._frame)
        v = pin.getFrameVelocity(model, data, self._frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return data.oMf[self._frame].translation.copy(), np.array(v.linear)

    def link_points(self, q, *, data=None) -> np.ndarray:
        """World positions [m] of the joint origins, base to tip, then the end-effector frame:
        a ``(dof + 1, 3)`` array (for drawing the robot)."""
        import pinocchio as pin

        model, data = self._model, self._data(data)
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        pin.updateFramePlacements(model, data)
        pts = [data.oMi[j].translation.copy() for j in range(1, model.njoints)]
        pts.append(data.oMf[self._frame].translation.copy())
        return np.array(pts)

    def terms(self, q, qd, *, data=None):
        """``M, C, G, X, J, Jdot`` at ``(q, qd)`` (units as :meth:`PlanarChain.terms`), copies."""
        M, C, G, X3, J6, Jd6 = self.raw_terms(self._data(data), np.ascontiguousarray(q, dtype=float),
                                               np.ascontiguousarray(qd, dtype=float))
        rows = self._rows
        return (np.triu(M) + np.triu(M, 1).T, C.copy(), G.copy(), X3[rows].copy(), J6[rows].copy(),
                Jd6[rows].copy())

    # -- model bounds ----------------------------------------------------------------
    def kinematic_tree(self):
        """This robot as a :class:`bilateral.model.robots.kinematic_tree.KinematicTree` (constants of
        its joints, bodies and end-effector frame over its joint limits), for proven bounds."""
        from bilateral.model.robots.kinematic_tree import KinematicTree

        return KinematicTree.from_pinocchio(self._model, self._frame, self._rows, self.urdf)

    def suprema(self):
        """Sampled estimates (from below) of ``Omega_i``, ``J_max`` and ``J2_max`` over the URDF
        joint limits (:func:`bilateral.model.robots.suprema.numeric_suprema`), computed once per model
        description: an independent cross-check of :meth:`gravity_bounds` and
        :meth:`jacobian_bounds`, which are proven."""
        return _chain_suprema(self)

    def gravity_bounds(self) -> np.ndarray:
        """``Omega_i >= sup_q |g_i(q)|`` over the joint limits [N m] (Property 4): upper bounds
        proven by interval branch-and-bound (:func:`bilateral.model.robots.model_bounds.model_bounds`)."""
        from bilateral.model.robots.model_bounds import model_bounds

        return np.array(model_bounds(self).omega, dtype=float)

    def jacobian_bounds(self) -> tuple[float, float]:
        """Proven ``(J_max, J2_max)`` over the joint limits [m], [m^2]."""
        from bilateral.model.robots.model_bounds import model_bounds

        b = model_bounds(self)
        return float(b.jacobian_max), float(b.jacobian2)

    @property
    def bounds_method(self) -> str:
        from bilateral.model.robots.model_bounds import model_bounds

        return model_bounds(self).method


@functools.lru_cache(maxsize=32)
def _chain_suprema(chain: UrdfChain):
    """:func:`bilateral.model.robots.suprema.numeric_suprema` of a chain over its joint limits, with a
    Data of this computation's own."""
    from bilateral.model.robots.suprema import numeric_suprema

    data = chain.create_data()
    lower, upper = chain.position_limits
    return numeric_suprema(lambda q: chain.gravity_torque(q, data=data), lambda q: chain.jacobian(q, data=data),
                           lower, upper)

