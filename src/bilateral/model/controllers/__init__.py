"""Control laws as pure functions of robot terms and signals, registered by name.

* ``"npd"``: the paper's nP+D law, eq. (7), :mod:`bilateral.model.controllers.npd`;
* ``"pd"``: the classical task-space P+D law with gravity compensation and the same
  sub-task term, ``tau = -Theta - J^T K_p e - Sigma phi`` -- eq. (7) with a linear ``P``,
  evaluated by the same function (:func:`bilateral.model.controllers.npd.npd_torque`, shaping code 2);
* ``"wave"``, ``"tdpa"``, ``"pd-joint"``: the field's baselines (wave variables, the time-domain
  passivity approach, joint-space P+d), :mod:`bilateral.model.controllers.baselines`.

:data:`CONTROLLERS` is the registry of the kinds: each one's module and the integrator it needs
(``None``: any). Its spec is the ``[controller]`` table of :mod:`bilateral.config.declarations` and its
code in the compiled kernel :data:`bilateral.model.controllers.baselines.CONTROLLER_CODES`; the tests check the
three list the same kinds. Code that dispatches on a kind looks it up with :func:`controller`,
which refuses an unknown one by name (an object built with ``dataclasses.replace`` bypasses the
scenario parser), never taking it for another kind.
"""

from __future__ import annotations

from dataclasses import dataclass

from bilateral.errors import ScenarioError

__all__ = ["CONTROLLERS", "Controller", "UnknownControllerError", "controller", "unknown_controller_message"]


@dataclass(frozen=True)
class Controller:
    """One controller kind: ``module``, where its laws are, ``certificate``, the name of the
    conditions its stability certificate checks (:func:`bilateral.analysis.stability.certify`), and
    ``method``, the integration method (``solver.method``) it needs, ``None`` for any, with the
    reason (``method_reason``)."""

    module: str
    certificate: str
    method: str | None = None
    method_reason: str = ""


_TDPA_NEEDS_RK4 = ("its passivity controller switches with the sign of each port's power, and the adaptive "
                   "method's steps collapse there: 1.5 million steps for 20 s of paper-s1")

CONTROLLERS = {"npd": Controller("bilateral.model.controllers.npd", "Theorem 1"),
               "pd": Controller("bilateral.model.controllers.npd", "P+D delay"),
               "wave": Controller("bilateral.model.controllers.baselines", "wave channel"),
               "tdpa": Controller("bilateral.model.controllers.baselines", "TDPA", method="rk4",
                                  method_reason=_TDPA_NEEDS_RK4),
               "pd-joint": Controller("bilateral.model.controllers.baselines", "joint-space P+d")}


class UnknownControllerError(ScenarioError):
    """A controller kind that is not in :data:`CONTROLLERS` (only an object built around the
    scenario parser, e.g. with ``dataclasses.replace``, can have one)."""


def controller(kind: object) -> Controller:
    """The registry entry of a controller kind.

    Raises
    ------
    UnknownControllerError
        If ``kind`` is not one of :data:`CONTROLLERS`; the message names it and the known kinds.
    """
    try:
        return CONTROLLERS[kind]  # type: ignore[index]
    except (KeyError, TypeError):
        raise UnknownControllerError(unknown_controller_message(kind)) from None


def unknown_controller_message(kind: object) -> str:
    """``controller.kind = <kind>: expected one of ...``: the house-style message for a kind that
    is not in :data:`CONTROLLERS`."""
    known = ", ".join(f'"{k}"' for k in CONTROLLERS)
    return (f"controller.kind = {kind!r}: expected one of {known} (an unknown kind is never run or certified as "
            "another one)")
