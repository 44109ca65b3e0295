"""Operator force profiles (on the local end-effector) and environments (on the remote one).

Operator force per task axis, by name (N, s):

* ``"constant"``: ``F = value``;
* ``"piecewise-linear"``: linear between ``points = [[t, F], ...]``, held outside;
* ``"hann"``: ``amplitude sin^2(pi (t - start) / width)`` for ``start <= t <= start + width``,
  zero outside;
* ``"sum"``: the sum of ``terms``.

Each axis is encoded for the compiled core as ``[n_terms, (kind, n_params, params...) ...]``.

Environments: ``"none"``, or ``"wall"`` -- a stiff spring-damper half-space acting only while
penetrated: with penetration ``delta = position - normal . X > 0`` it pushes along ``normal``
with ``max(0, stiffness delta - damping normal . Xdot)`` [N] (unilateral, so passive).

:func:`force_value` and :func:`wall_force` are plain Python on NumPy arrays, for the tests,
the NumPy reference loop (:mod:`bilateral.sim.reference`) and analysis; the simulation's
per-step versions are the compiled core's (``src/core/forces/forces.hpp``), which reads the
same encodings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bilateral.model.channel import table_value

__all__ = [
    "ConstantForce",
    "HannPulse",
    "PiecewiseLinearForce",
    "SumForce",
    "Wall",
    "encode_axis",
    "force_value",
    "wall_force",
]

KIND_CONSTANT = 0
KIND_TABLE = 1
KIND_HANN = 2


@dataclass(frozen=True)
class ConstantForce:
    """``F(t) = value`` [N]."""

    value: float

    def terms(self):
        return [(KIND_CONSTANT, [self.value])]

    def breakpoints(self) -> list[float]:
        return []


@dataclass(frozen=True)
class PiecewiseLinearForce:
    """Linear between ``points = ((t, F), ...)``, held constant outside [s, N]."""

    points: tuple[tuple[float, float], ...]

    def terms(self):
        ts = [p[0] for p in self.points]
        fs = [p[1] for p in self.points]
        return [(KIND_TABLE, [float(len(ts)), *ts, *fs])]

    def breakpoints(self) -> list[float]:
        return [p[0] for p in self.points]


@dataclass(frozen=True)
class HannPulse:
    """``amplitude sin^2(pi (t - start) / width)`` inside ``[start, start + width]`` [N, s]."""

    amplitude: float
    start: float
    width: float

    def terms(self):
        return [(KIND_HANN, [self.amplitude, self.start, self.width])]

    def breakpoints(self) -> list[float]:
        return [self.start, self.start + self.width]


@dataclass(frozen=True)
class SumForce:
    """The sum of several force profiles."""

    terms_: tuple

    def terms(self):
        out = []
        for term in self.terms_:
            out.extend(term.terms())
        return out

    def breakpoints(self) -> list[float]:
        return sorted({b for term in self.terms_ for b in term.breakpoints()})


def encode_axis(profile) -> np.ndarray:
    """Flat float encoding of one axis' force profile for :func:`force_value`."""
    terms = profile.terms()
    out = [float(len(terms))]
    for kind, params in terms:
        out.extend([float(kind), float(len(params)), *map(float, params)])
    return np.array(out)


def force_value(enc, t) -> float:
    """Force [N] at time ``t`` [s] of an axis encoded by :func:`encode_axis`.

    Parameters
    ----------
    enc : (k,) float array
        The axis' encoding ``[n_terms, (kind, n_params, params...) ...]``.
    t : float
        Time [s].

    Returns
    -------
    float
        The sum of the terms' forces [N].
    """
    n = int(enc[0])
    pos = 1
    total = 0.0
    for _ in range(n):
        kind = int(enc[pos])
        npar = int(enc[pos + 1])
        if kind == KIND_CONSTANT:
            total += float(enc[pos + 2])
        elif kind == KIND_TABLE:
            total += float(table_value(enc[pos + 2 : pos + 2 + npar], t))
        else:
            amp = float(enc[pos + 2])
            start = float(enc[pos + 3])
            width = float(enc[pos + 4])
            if start <= t <= start + width:
                sv = math.sin(math.pi * (t - start) / width)
                total += amp * sv * sv
        pos += 2 + npar
    return total


@dataclass(frozen=True)
class Wall:
    """A stiff wall: the half-space ``normal . X < position`` is inside.

    Parameters
    ----------
    position : float
        Offset of the wall plane along ``normal`` [m].
    normal : tuple of float
        Outward normal (normalised on use).
    stiffness : float
        [N/m].
    damping : float
        [N s/m], acts only while penetrated.
    """

    position: float
    normal: tuple[float, ...]
    stiffness: float
    damping: float = 0.0

    def encode(self) -> np.ndarray:
        n = np.asarray(self.normal, dtype=float)
        n = n / np.linalg.norm(n)
        return np.array([self.position, *n, self.stiffness, self.damping])


def wall_force(params, X, Xd, F) -> float:
    """Wall force on the end-effector [N], written into ``F``; returns the penetration [m].

    Parameters
    ----------
    params : (z + 3,) float array
        ``[position, n_1..n_z, stiffness, damping]`` (:meth:`Wall.encode`) [m, 1, N/m, N s/m].
    X, Xd : (z,) float arrays
        End-effector position [m] and velocity [m/s].
    F : (z,) float array, written
        The wall's force on the end effector [N], along the normal, zero outside the wall.

    Returns
    -------
    float
        The penetration ``delta = position - normal . X`` [m] (positive inside).
    """
    z = X.shape[0]
    pos = float(params[0])
    k = float(params[1 + z])
    c = float(params[2 + z])
    nx = 0.0
    nv = 0.0
    for j in range(z):
        nx += float(params[1 + j]) * float(X[j])
        nv += float(params[1 + j]) * float(Xd[j])
    delta = pos - nx
    mag = 0.0
    if delta > 0.0:
        mag = k * delta - c * nv
        mag = max(mag, 0.0)
    for j in range(z):
        F[j] = mag * params[1 + j]
    return delta
