"""The wave-variable baseline's defaults keep the passivity the scheme is chosen for
(Niemeyer & Slotine 1991; Lozano, Chopra & Spong 2002): with ``controller.kind = "wave"`` and
nothing else set, the channel's energy ``E_ch = int (p_l + p_r) dt`` never goes below 0. The
drift correction of Chopra, Spong & Lozano (2006), which generates energy, is an opt-in that the
certificate labels (the control: the same check fails on it)."""

from __future__ import annotations

import numpy as np
import pytest

from bilateral.analysis.stability import certify
from bilateral.config.scenario import load_scenario
from bilateral.sim.run import simulate
from bilateral.sim.trajectory import position_error

DAMPING = {"sigma_local": 1.86, "sigma_remote": 6.24}  # paper-s1's
HALF_SECOND = {"forward": {"kind": "constant", "value": 0.5}, "backward": {"kind": "constant", "value": 0.5}}
# J: the adaptive integrator's error on E_ch (a quadrature outside its error control) measured on
# the uncorrected channel is 1.5e-7 J under paper-s1's delay (rtol 1e-6; 2e-3 J flows through it)
# and at most 8.5e-7 J in the runs tried; the generated energy this guards against is 6.9 J
TOLERANCE = 1e-6


def _wave(duration: float, channel: dict | None = None, **controller):
    changes: dict = {"controller": {"kind": "wave", **DAMPING, **controller}}
    if channel is not None:
        changes["channel"] = channel
    return load_scenario("paper-s1").with_duration(duration).with_changes(changes)


def test_the_wave_default_has_no_drift_correction_and_a_certificate_without_caveat():
    sc = _wave(5.0)
    assert sc.controller.drift_gain == 0.0
    verdict = certify(sc).verdict
    assert verdict == "wave channel passive"
    opt_in = certify(_wave(5.0, drift_gain=1.0)).verdict
    assert "drift correction (drift_gain = 1 1/s)" in opt_in and "outside the passivity argument" in opt_in


@pytest.mark.parametrize("channel", [HALF_SECOND, None], ids=["constant-0.5s", "paper-s1-time-varying"])
def test_default_wave_channel_energy_never_goes_negative(channel):
    """paper-s1, 40 s, the wave scheme's defaults: ``E_ch(t) >= -TOLERANCE`` at every recorded
    sample (10 ms), under a constant 0.5 s delay each way and under paper-s1's own
    ``0.1 + 0.1 sin t`` (with the sqrt(1 - d') scaling)."""
    tr = simulate(_wave(40.0, channel)).trajectory
    e = np.asarray(tr["channel_energy"])
    assert e.min() >= -TOLERANCE
    assert e.max() > 1e-3  # energy did flow through the channel (8e-3 J under 0.5 s)


def test_the_opt_in_drift_correction_generates_energy_where_the_default_does_not():
    """The control for the check above, in the case the test campaign found: under the same
    constant 0.5 s delay the opt-in correction removes paper-s1's 1.48 m initial offset (to
    1.6 mm) while ``E_ch`` falls steadily to -6.9 J; the default keeps the offset."""
    corrected = simulate(_wave(40.0, HALF_SECOND, drift_gain=1.0)).trajectory
    e = np.asarray(corrected["channel_energy"])
    assert e.min() < -1.0
    assert e[-1] < e[len(e) // 2] < 0.0  # still falling at the end
    assert position_error(corrected)[-1] < 5e-3
    plain = simulate(_wave(40.0, HALF_SECOND)).trajectory
    assert position_error(plain)[-1] > 1.0
