"""Every dispatch on a controller kind is explicit: an unknown kind (a scenario built with
``dataclasses.replace`` around the parser) is refused by name, never certified or run as
another kind; an unknown code in a plan gives a NaN torque in the kernel, never TDPA."""

from __future__ import annotations

import dataclasses
import warnings

import pytest

from bilateral.config import sweep_rules
from bilateral.config.scenario import CONTROLLER_KINDS, ScenarioError, load_scenario, scenario_to_dict
from bilateral.model.controllers import CONTROLLERS, UnknownControllerError, controller
from bilateral.model.controllers.baselines import CONTROLLER_CODES, controller_code, encode_controller

UNKNOWN = "tdpa2"  # a slip for a known kind: it must not become any kind
NAMED = r"controller.kind = 'tdpa2': expected one of \"npd\", \"pd\", \"wave\", \"tdpa\", \"pd-joint\""


def _s1(duration: float = 0.5, **changes):
    return load_scenario("paper-s1").with_duration(duration).with_changes(changes)


def _with_kind(c, kind: str = UNKNOWN):
    """A copy of the controller spec ``c`` whose kind is forced to ``kind`` (each kind's class sets
    its own: only code that bypasses it, as here, can make an unknown one)."""
    forced = dataclasses.replace(c)
    object.__setattr__(forced, "kind", kind)
    return forced


def _forced(sc, kind: str = UNKNOWN):
    """``sc`` with its controller's kind forced to ``kind``, bypassing the parser."""
    return dataclasses.replace(sc, controller=_with_kind(sc.controller, kind))


def test_the_registry_the_schema_and_the_kernel_codes_list_the_same_kinds():
    assert tuple(CONTROLLERS) == CONTROLLER_KINDS
    assert set(CONTROLLER_CODES) == set(CONTROLLERS)
    assert len({CONTROLLER_CODES[k] for k in ("wave", "tdpa", "pd-joint", "npd")}) == 4


@pytest.mark.parametrize("kind", [UNKNOWN, "", None, 2, "NPD"])
def test_an_unknown_kind_is_refused_by_name(kind):
    with pytest.raises(UnknownControllerError, match=r"controller.kind = .*: expected one of"):
        controller(kind)
    with pytest.raises(UnknownControllerError, match=r"controller.kind = .*: expected one of"):
        controller_code(kind)
    assert issubclass(UnknownControllerError, ScenarioError)  # the CLI reports it as invalid input


def test_a_plan_never_encodes_an_unknown_kind():
    c = _s1().controller
    assert encode_controller(c)[0] == CONTROLLER_CODES["npd"]
    with pytest.raises(UnknownControllerError, match=NAMED):
        encode_controller(_with_kind(c))


@pytest.mark.parametrize("base", [{}, {"controller": {"kind": "pd-joint", "kp": 5.0, "sigma_local": 1.86,
                                                      "sigma_remote": 6.24},
                                       "remote": {"model": "planar", "link_lengths": [0.38, 0.38],
                                                  "link_masses": [0.3, 0.3], "torque_limit": 20.0,
                                                  "q0": [0.5, 1.0]},
                                       "subtask": {"kind": "none"}}])
def test_certify_refuses_an_unknown_kind(base):
    """Before: an unknown kind was certified by Theorem 1 as the nP+D law."""
    from bilateral.analysis.stability import certify

    sc = _s1(5.0, **base)
    assert certify(sc).verdict  # the known kind is certified
    with pytest.raises(UnknownControllerError, match=NAMED):
        certify(_forced(sc))


@pytest.mark.parametrize("method", ["auto", "rk4"])
def test_simulate_and_compile_plan_refuse_an_unknown_kind(method):
    """Before: a bare KeyError from the encoding, after the workspace sampling."""
    from bilateral.sim.plan import compile_plan
    from bilateral.sim.run import simulate

    sc = _forced(_s1(**{"solver.method": method}))
    with pytest.raises(UnknownControllerError, match=NAMED):
        compile_plan(sc)
    with pytest.raises(UnknownControllerError, match=NAMED):
        simulate(sc, progress=False)


def test_an_unknown_method_is_refused_not_run_as_rk4():
    from bilateral.sim.plan import compile_plan
    from bilateral.sim.run import simulate

    sc = _s1()
    sc = dataclasses.replace(sc, solver=dataclasses.replace(sc.solver, method="rk45"))
    with pytest.raises(ScenarioError, match=r"solver.method = 'rk45': expected one of 'auto', 'rk4'"):
        compile_plan(sc)
    with pytest.raises(ScenarioError, match=r"solver.method = 'rk45'"):
        simulate(sc, progress=False)


def test_writing_back_and_compare_refuse_an_unknown_kind():
    from bilateral.batch.compare import controller_variant

    sc = _forced(_s1())
    with pytest.raises(ScenarioError, match=r"controller.kind = 'tdpa2': expected one of"):
        scenario_to_dict(sc)  # before: StopIteration from the schema's kind lookup
    for variant in ("wave", "pd-joint", "npd"):
        with pytest.raises(UnknownControllerError, match=NAMED):
            controller_variant(sc, variant)


def test_the_schema_kind_lookup_names_an_unknown_kind():
    with pytest.raises(ScenarioError, match=r"channel.forward.kind = 'sine': expected one of constant, sinusoid"):
        sweep_rules.table_at("channel.forward").kind("sine")


def test_the_core_cannot_be_built_with_an_unknown_code_and_never_runs_it_as_tdpa():
    """A plan whose code was changed after it was built (no encoding gives one): the compiled
    core refuses to construct its closed loop, naming the code. Before: the numba kernel ran TDPA
    (its ``else``), then turned the state NaN."""
    from bilateral.sim.plan import compile_plan
    from bilateral.sim.run import run_plan

    sc = _s1(0.5, **{"solver.method": "rk4"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = compile_plan(sc)
    ctrl = plan.ctrl.copy()
    ctrl[0] = 7.0
    with pytest.raises(ValueError, match=r"controller code 7\.0+: expected 0 \(npd, pd\), 1 \(wave\)"):
        run_plan(dataclasses.replace(plan, ctrl=ctrl), progress=False)
    ctrl[0] = CONTROLLER_CODES["tdpa"]
    ctrl[1] = 0.01
    status, *_ = run_plan(dataclasses.replace(plan, ctrl=ctrl), progress=False)
    assert status == "finished"  # the same plan with TDPA's code runs


def test_each_kind_is_its_own_spec_class_and_another_kinds_field_is_refused():
    from bilateral.config.specs import CONTROLLER_SPECS, WaveSpec

    assert set(CONTROLLER_SPECS) == set(CONTROLLERS)
    assert all(cls.__dataclass_fields__["kind"].default == kind for kind, cls in CONTROLLER_SPECS.items())
    c = _s1().controller
    with pytest.raises(ValueError, match="init=False"):
        dataclasses.replace(c, kind="wave")  # a kind is a class, not a field to overwrite
    with pytest.raises(TypeError, match="joint_kp"):
        c.as_kind("wave", joint_kp=5.0)  # pd-joint's field on the wave scheme
    wave = c.as_kind("wave", wave_scaling="none")
    assert isinstance(wave, WaveSpec) and wave.kind == "wave" and wave.sigma_remote == c.sigma_remote
    assert not hasattr(c, "wave_impedance")  # nP+D carries no other kind's fields
