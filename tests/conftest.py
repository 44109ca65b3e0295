"""Shared fixtures: shortened paper scenarios (the full runs belong to `make reproduce`)."""

from __future__ import annotations

import pathlib
from dataclasses import replace

import pytest

from bilateral.config.scenario import load_scenario


def shortened(name: str, duration: float, **solver):
    sc = load_scenario(name)
    sc = replace(sc, duration=duration)
    if solver:
        sc = replace(sc, solver=replace(sc.solver, **solver))
    return sc


@pytest.fixture
def short_s1():
    return shortened("paper-s1", 2.0)


@pytest.fixture
def short_s3():
    return shortened("paper-s3", 2.0)


def capture_figures(mp: pytest.MonkeyPatch) -> dict:
    """Record, by file name, every matplotlib figure saved while ``mp`` is active."""
    from matplotlib.figure import Figure

    figures: dict = {}
    savefig = Figure.savefig

    def spy(fig, fname, *args, **kwargs):
        figures[pathlib.Path(fname).name] = fig
        return savefig(fig, fname, *args, **kwargs)

    mp.setattr(Figure, "savefig", spy)
    return figures


@pytest.fixture
def captured(monkeypatch):
    """Figures saved as PNG, keyed by file name."""
    return capture_figures(monkeypatch)


@pytest.fixture
def link(tmp_path):
    """Ports, a key and the emulator with paper-s1's delays (0.1 + 0.1 sin t both ways), on
    loopback: ``(local_port, remote_port, relay_local_port, relay_remote_port, key_path, relay)``."""
    from bilateral.live.netem import LinkModel, UdpRelay, free_udp_ports
    from bilateral.live.packets import keygen

    local_port, remote_port, relay_l, relay_r = free_udp_ports(4)
    key = keygen(tmp_path / "link.key")
    sc = load_scenario("paper-s1")
    relay = UdpRelay(("127.0.0.1", local_port), ("127.0.0.1", remote_port), ("127.0.0.1", relay_l),
                     ("127.0.0.1", relay_r), LinkModel(sc.forward), LinkModel(sc.backward)).start()
    yield local_port, remote_port, relay_l, relay_r, key, relay
    relay.stop()


class PassThroughDriver:
    """A robot driver that forwards to another (e.g. a live side's simulated robot) under a
    class of its own: a :class:`bilateral.live.side.Side` on it composes its tick from its parts
    (the law, the passivity observer, the driver's write) instead of the core's fused tick."""

    def __init__(self, robot):
        self.robot, self.period = robot, robot.period

    def read(self):
        return self.robot.read()

    def write(self, tau):
        self.robot.write(tau)


#: the test folders by layer of the suite: ``unit`` (one module or a few, fast), ``system`` (whole
#: runs, the command line, figures, sweeps, studies), ``live`` (real-time processes over loopback:
#: nodes, the emulator, the console's network loop, franky-sim), ``browser`` (the console's page
#: in Chromium), ``netns`` (two network namespaces, when root)
FOLDERS = ("unit", "system", "live", "browser", "netns")
#: folders whose tests run real-time processes and bound their timing: marked ``realtime``, so that
#: ``make test`` runs them one after another on an otherwise idle machine, after the rest ran in
#: two workers (``pytest -n 2 -m "not realtime"``): beside another worker's tests their timing
#: bounds failed
REALTIME_FOLDERS = frozenset({"live", "browser", "netns"})


def pytest_collection_modifyitems(config, items):
    """``realtime`` and ``slow`` by folder: every test of a real-time folder is both; a unit or
    system test is slow when it says so (``@pytest.mark.slow``: above 0.3 s here), so that
    ``pytest -m "not slow"`` runs every module's fast tests."""
    for item in items:
        folder = item.path.parent.name
        if folder not in FOLDERS:
            raise pytest.UsageError(f"{item.path}: a test belongs in one of tests/{{{','.join(FOLDERS)}}}/")
        if folder in REALTIME_FOLDERS:
            item.add_marker(pytest.mark.realtime)
            item.add_marker(pytest.mark.slow)
