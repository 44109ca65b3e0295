"""A controller kind names the integrator it needs: TDPA runs on RK4 when ``solver.method`` is
left out (its step: ``solver.step``, else the default-step rule), an explicit other method is
refused by name, and the written-back scenario leaves the method to the kind."""

from __future__ import annotations

import dataclasses
import warnings

import pytest
import tomli_w

from bilateral.config.scenario import ScenarioError, load_scenario, parse_scenario, scenario_to_dict
from bilateral.model.controllers import CONTROLLERS

TDPA = {"kind": "tdpa", "phi": 2.0, "sigma_local": 1.86, "sigma_remote": 6.24}  # paper-s1's damping
NPD = {"kind": "npd", "phi": 2.0, "sigma_local": 1.86, "sigma_remote": 6.24}
REFUSED = (r'solver.method = .auto.: expected "rk4" with controller.kind = "tdpa" \(its passivity controller '
           r'switches.*leave solver.method out .*or set solver.method = "rk4"')


def _s1(duration: float = 0.5, **changes):
    return load_scenario("paper-s1").with_duration(duration).with_changes(changes)


def _file(tmp_path, solver: dict | None):
    """paper-s1 as a file with a TDPA controller and the ``[solver]`` table ``solver``."""
    raw = scenario_to_dict(_s1(0.5))
    raw["controller"] = dict(TDPA)
    raw.pop("solver")
    if solver is not None:
        raw["solver"] = solver
    path = tmp_path / "tdpa.toml"
    path.write_text(tomli_w.dumps(raw))
    return path


def test_the_registry_says_tdpa_needs_rk4():
    assert CONTROLLERS["tdpa"].method == "rk4"
    assert all(CONTROLLERS[k].method is None for k in ("npd", "pd", "wave", "pd-joint"))


def test_tdpa_without_a_method_runs_on_rk4_and_records_it():
    from bilateral.analysis.summary import summarize
    from bilateral.sim.plan import default_step
    from bilateral.sim.run import simulate

    sc = _s1(controller=TDPA)
    assert sc.solver.method == "rk4" and sc.solver.step is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = simulate(sc, progress=False)
    assert result.status == "finished"
    assert result.method == "rk4" and result.rejected_steps == 0
    assert result.step == default_step(sc)  # the RK4 path's default-step rule
    summary = summarize(result)
    assert summary["method"] == "rk4"
    assert summary["step"] == result.step


def test_tdpa_takes_the_files_step(tmp_path):
    sc = load_scenario(_file(tmp_path, {"step": 1e-3}))
    assert (sc.solver.method, sc.solver.step) == ("rk4", 1e-3)
    from bilateral.sim.plan import compile_plan

    assert compile_plan(sc).step == pytest.approx(1e-3, rel=1e-6)


def test_a_file_without_a_solver_table_runs_tdpa_on_rk4(tmp_path):
    assert load_scenario(_file(tmp_path, None)).solver.method == "rk4"
    assert load_scenario(_file(tmp_path, {"method": "rk4"})).solver.method == "rk4"


def test_an_explicit_auto_with_tdpa_is_refused_naming_the_field(tmp_path):
    with pytest.raises(ScenarioError, match=REFUSED):
        load_scenario(_file(tmp_path, {"method": "auto"}))
    with pytest.raises(ScenarioError, match=REFUSED):
        _s1(controller=TDPA, **{"solver.method": "auto"})


def test_a_replaced_tdpa_controller_on_the_adaptive_method_is_refused():
    """A scenario built around the parser gets the same rule (before: TDPA ran adaptively)."""
    from bilateral.sim.plan import compile_plan
    from bilateral.sim.run import simulate

    npd = _s1()
    assert npd.solver.method == "auto"
    tdpa = _s1(controller=TDPA).controller
    with pytest.raises(ScenarioError, match=REFUSED):  # when the scenario is made (bilateral.config.rules)
        dataclasses.replace(npd, controller=tdpa)
    # and so never reaches the simulation: the rule runs on every Scenario made
    with pytest.raises(ScenarioError, match=REFUSED):
        compile_plan(dataclasses.replace(npd, controller=tdpa))
    with pytest.raises(ScenarioError, match=REFUSED):
        simulate(dataclasses.replace(npd, controller=tdpa), progress=False)


def test_the_written_back_scenario_leaves_the_method_to_the_kind():
    sc = _s1(controller=TDPA)
    raw = scenario_to_dict(sc)
    assert "method" not in raw["solver"]  # implied by the kind, as "rk4" is by a step
    assert parse_scenario(raw) == sc
    # a sweep or override switching the kind gets the new kind's default, both ways
    assert sc.with_changes({"controller": NPD}).solver.method == "auto"
    assert _s1(controller=NPD).with_changes({"controller": TDPA}).solver.method == "rk4"
    # an npd scenario that set RK4 without a step keeps it written
    rk4 = _s1(controller=NPD, **{"solver.method": "rk4"})
    assert scenario_to_dict(rk4)["solver"]["method"] == "rk4"
    assert rk4.with_changes({"controller": TDPA}).solver.method == "rk4"


def test_compare_runs_its_tdpa_variant_on_rk4_from_an_adaptive_scenario():
    from bilateral.batch.compare import controller_variant

    sc = _s1()
    assert sc.solver.method == "auto"
    v = controller_variant(sc, "tdpa")
    assert (v.solver.method, v.solver.step) == ("rk4", None)
    stepped = controller_variant(sc.with_step(1e-3), "tdpa")
    assert (stepped.solver.method, stepped.solver.step) == ("rk4", None)


def test_the_listing_tells_the_default():
    from bilateral.config.listing import listing_text

    line = next(ln for ln in listing_text().splitlines() if "integration method" in ln)
    assert 'controller.kind = "tdpa"' in line
