"""The console in a real browser: Debian's Chromium driven by Playwright (its own browser download
is never used). A person's drag of the local end effector moves it, the remote robot follows after
the delay, a slider changes the certificate's verdict; screenshots are kept as artefacts
(``$BILATERAL_TEST_ARTIFACTS`` or ``test-artifacts/``, ``console/*.png``).

Skipped, with the reason, when no Chromium is installed: ``apt-get install chromium`` (CI does)."""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM),
                                reason="no Chromium on this machine: apt-get install chromium (CI installs it)")
sync_api = pytest.importorskip("playwright.sync_api")
pytest.importorskip("uvicorn")

from bilateral.config.scenario import load_scenario  # noqa: E402
from bilateral.console.server import build_console, serve  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("BILATERAL_TEST_ARTIFACTS", ROOT / "test-artifacts")) / "console"
#: Chromium's flags for a closed network (no background connections, no sandbox as root)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _at_rest_together(point=(0.45, 0.35)):
    """paper-s1 with both end effectors starting at rest at ``point`` [m] (so the remote's motion is
    the operator's, not its own convergence): joint angles by least squares on the kinematics."""
    import numpy as np
    from scipy.optimize import least_squares

    sc = load_scenario("paper-s1")
    q0 = {}
    for side, guess in (("local", [0.3, 1.2]), ("remote", [0.2, 0.9, 0.6])):
        chain = getattr(sc, side).chain()
        fit = least_squares(lambda q, c=chain: c.joint_points(q)[-1] - np.array(point), guess, xtol=1e-15, ftol=1e-15,
                            gtol=1e-15)
        assert np.linalg.norm(chain.joint_points(fit.x)[-1] - point) < 1e-10
        q0[side] = fit.x.tolist()
    return sc.with_changes({"local.q0": q0["local"], "remote.q0": q0["remote"], "local.qd0": [0.0, 0.0],
                            "remote.qd0": [0.0, 0.0, 0.0], "name": "at-rest"})


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    app = build_console(_at_rest_together(), 1000.0, tmp_path_factory.mktemp("records"))
    port = _free_port()
    holder: dict = {}
    thread = threading.Thread(target=serve, args=(app, "127.0.0.1", port, lambda s: holder.setdefault("server", s)),
                              daemon=True)
    thread.start()
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.05)
    yield app, f"http://127.0.0.1:{port}/?token={app.token}"
    holder["server"].should_exit = True
    thread.join(timeout=5.0)


@pytest.fixture(scope="module")
def page(console, tmp_path_factory):
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True)
        # bypass_csp: the page forbids eval (its CSP); Playwright's wait_for_function needs it for the test
        context = browser.new_context(viewport={"width": 1280, "height": 960}, bypass_csp=True)
        pg = context.new_page()
        errors: list[str] = []
        pg.on("pageerror", lambda exc: errors.append(str(exc)))
        pg.goto(console[1])
        pg.wait_for_function("document.body.dataset.connected === 'true' && +document.body.dataset.t > 0.3",
                             timeout=15_000)
        yield pg
        assert not errors, errors
        browser.close()


def _shot(pg, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / name
    pg.screenshot(path=str(path), full_page=True)
    assert path.stat().st_size > 10_000
    return path


def _sample(pg) -> dict:
    return pg.evaluate("""() => { const d = document.body.dataset;
        return {t: +d.t, lx: +d.localX, ly: +d.localY, rx: +d.remoteX, ry: +d.remoteY, holds: d.holds,
                delay: +d.delayBackward, fx: +d.forceX, role: d.role}; }""")


def _set_slider(pg, name: str, value: float) -> None:
    pg.evaluate("""([id, v]) => { const el = document.getElementById(id); el.value = v;
        el.dispatchEvent(new Event('input', {bubbles: true})); }""", [name, value])


def test_the_page_draws_both_robots_and_the_person_is_the_operator(page):
    s = _sample(page)
    assert s["role"] == "operator" and s["t"] > 0.3
    _shot(page, "01-start.png")


def test_dragging_the_local_end_effector_moves_it_and_the_remote_follows_after_the_delay(page):
    # a constant 0.3 s delay both ways first, through the sliders
    _set_slider(page, "delay_amplitude", 0.0)
    _set_slider(page, "delay_offset", 0.3)
    page.wait_for_function("Math.abs(+document.body.dataset.delayBackward - 0.3) < 1e-9", timeout=5_000)
    time.sleep(1.0)
    box = page.locator("#scene").bounding_box()
    ex = float(page.locator("#scene").get_attribute("data-ee-px"))
    ey = float(page.locator("#scene").get_attribute("data-ee-py"))
    start = _sample(page)
    page.mouse.move(box["x"] + ex, box["y"] + ey)
    page.mouse.down()
    samples = []
    for i in range(1, 16):
        page.mouse.move(box["x"] + ex + 5 * i, box["y"] + ey)
        samples.append(_sample(page))
        time.sleep(0.02)
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        samples.append(_sample(page))
        time.sleep(0.02)
    _shot(page, "02-dragging.png")
    page.mouse.up()
    assert max(s["fx"] for s in samples) > 0.1  # the drag became a force on the local end effector
    moved_l = [s for s in samples if s["lx"] - start["lx"] > 0.005]
    moved_r = [s for s in samples if s["rx"] - start["rx"] > 0.005]
    assert moved_l and moved_r, "both robots move towards the drag"
    lag = moved_r[0]["t"] - moved_l[0]["t"]
    assert lag >= 0.25, f"the remote starts {lag:.3f} s after the local: expected the 0.3 s delay"
    assert samples[-1]["lx"] - start["lx"] > 0.05 and samples[-1]["rx"] - start["rx"] > 0.01


def test_a_slider_changes_the_verdict_and_names_the_failing_condition(page):
    # the verdict is on the sampled loop the console runs at 1 kHz: with the paper's delays, the
    # gains of `bilateral tune --rate 1000` are certified (paper-s1's own fail (ZOH) there)
    from bilateral.analysis.stability import tune

    c = tune(_at_rest_together(), rate=1000.0)[0].controller
    _set_slider(page, "delay_offset", 0.1)
    _set_slider(page, "delay_amplitude", 0.1)
    for name, value in (("phi", c.phi[0]), ("sigma_local", c.sigma_local[0]), ("sigma_remote", c.sigma_remote[0])):
        _set_slider(page, name, value)
    page.wait_for_function("document.body.dataset.holds === 'true'", timeout=5_000)
    assert "Theorem 1 holds (the sampled loop at 1000 Hz" in page.locator("#verdict").inner_text()
    _set_slider(page, "phi", 15.0)
    page.wait_for_function("document.body.dataset.holds === 'false'", timeout=5_000)
    text = page.locator("#verdict").inner_text()
    assert "(31)" in text and "Not certified" in text
    _shot(page, "03-verdict-fails.png")
    _set_slider(page, "phi", c.phi[0])
    page.wait_for_function("document.body.dataset.holds === 'true'", timeout=5_000)
    own = _at_rest_together().controller  # the scenario's own gains, for the tests below
    for name in ("phi", "sigma_local", "sigma_remote"):
        _set_slider(page, name, getattr(own, name)[0])
    page.wait_for_function("document.body.dataset.holds === 'false'", timeout=5_000)


def test_a_second_page_is_a_viewer(console, page):
    context = page.context.browser.new_context(bypass_csp=True)
    other = context.new_page()
    other.goto(console[1])
    other.wait_for_function("document.body.dataset.role !== ''", timeout=10_000)
    assert other.evaluate("document.body.dataset.role") == "viewer"
    context.close()


def test_the_operator_leaving_makes_the_waiting_viewer_the_operator(console, page):
    url = console[1]
    context = page.context.browser.new_context(bypass_csp=True)
    other = context.new_page()
    try:
        other.goto(url)
        other.wait_for_function("document.body.dataset.role === 'viewer'", timeout=10_000)
        page.goto("about:blank")  # the operator leaves
        other.wait_for_function("document.body.dataset.role === 'operator'", timeout=10_000)
        assert other.locator("#role").inner_text() == "you drive the local robot"
        page.goto(url)  # back, as a viewer; then the other page leaves and this one drives again
        page.wait_for_function("document.body.dataset.role === 'viewer'", timeout=10_000)
    finally:
        context.close()
    page.wait_for_function("document.body.dataset.role === 'operator' && +document.body.dataset.t > 0.3",
                           timeout=10_000)
    assert page.locator("#role").inner_text() == "you drive the local robot"


def test_the_sliders_send_the_gains_back_unrounded(console, page):
    """paper-s1's sigma_local is 1.86 N m s/rad: a slider stepped by 0.05 held 1.85 and sent it
    back with every settings change (the delay and phi sliders moved above)."""
    app, _ = console
    assert page.evaluate("document.getElementById('sigma_local').value") == "1.86"
    _set_slider(page, "phi", 2.5)
    page.wait_for_function("document.getElementById('phi').nextElementSibling.textContent === '2.5'", timeout=5_000)
    end = time.monotonic() + 5.0
    while app.console.loop.settings.phi != 2.5 and time.monotonic() < end:
        time.sleep(0.02)
    s = app.console.loop.settings
    assert (s.phi, s.sigma_local, s.sigma_remote) == (2.5, 1.86, 6.24)
    assert page.locator("#sigma_local + span").inner_text() == "1.86"
    _set_slider(page, "phi", 2.0)


def test_a_urdf_scene_is_drawn_in_3d_and_the_panda_follows_a_drag(page):
    pytest.importorskip("pinocchio")
    page.select_option("#scenario", "panda-wall")
    # (on a fresh install the URDF side's compiled code is built first: up to a minute or two)
    page.wait_for_function("document.body.dataset.dim === '3' && +document.body.dataset.t > 0.2", timeout=240_000)
    page.wait_for_function("+document.body.dataset.t > 6.0", timeout=30_000)  # the pair has converged
    box = page.locator("#scene").bounding_box()
    ex = float(page.locator("#scene").get_attribute("data-ee-px"))
    ey = float(page.locator("#scene").get_attribute("data-ee-py"))
    start = page.evaluate("({lx: +document.body.dataset.localX, rx: +document.body.dataset.remoteX, "
                          "t: +document.body.dataset.t})")
    page.mouse.move(box["x"] + ex, box["y"] + ey)
    page.mouse.down()
    for i in range(1, 16):  # to the right on the screen: +x (and -y) in the world, in the view plane
        page.mouse.move(box["x"] + ex + 4 * i, box["y"] + ey)
        time.sleep(0.02)
    time.sleep(2.0)
    _shot(page, "04-panda-3d.png")
    end = page.evaluate("({lx: +document.body.dataset.localX, rx: +document.body.dataset.remoteX, "
                        "fx: +document.body.dataset.forceX})")
    page.mouse.up()
    assert end["fx"] > 0.1
    assert end["lx"] - start["lx"] > 0.01 and end["rx"] - start["rx"] > 0.005
