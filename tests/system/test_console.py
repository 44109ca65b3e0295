"""The operator's console: the loop against its offline replay and the offline kernel, message
validation, and the server's security and robustness (Starlette's test client)."""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.analysis.stability import tune
from bilateral.config.scenario import load_scenario
from bilateral.console.loop import ConsoleLoop, ConsoleSettings, VirtualCoupling, console_scenario
from bilateral.console.messages import MAX_MESSAGE_BYTES, MessageError, parse_message
from bilateral.console.realtime import RealTimeConsole
from bilateral.io.records import joint_states
from bilateral.live.replay import replay_node


def _drive(loop: ConsoleLoop, ticks: int, push=(0.12, 0.05), start=100, stop=900):
    for k in range(ticks):
        target = None if not start <= k < stop else loop.local.robot.X + np.array(push)
        loop.tick(target)


# ----------------------------------------------------------------------------- the loop
def test_virtual_coupling_is_a_capped_spring_damper():
    c = VirtualCoupling(stiffness=40.0, damping=4.0, max_force=10.0)
    F = c.force([0.1, 0.0], np.zeros(2), np.array([0.0, 0.5]))
    assert np.allclose(F, [4.0, -2.0])
    big = c.force([5.0, 0.0], np.zeros(2), np.zeros(2))
    assert np.linalg.norm(big) == pytest.approx(10.0) and big[0] > 0


def test_a_recorded_console_run_replays_to_round_off(tmp_path):
    loop = ConsoleLoop(load_scenario("paper-s1"))
    loop.start_recording()
    _drive(loop, 1500)
    rows = loop.stop_recording()
    out = loop.record_to(rows, tmp_path / "rec")
    for side in ("local", "remote"):
        _, cols, states = replay_node(out / side)
        assert np.max(np.abs(states - joint_states(cols, side))) <= 1e-12
    summary = json.loads((out / "local" / "summary.json").read_text())
    assert summary["operator"] == "console" and summary["ticks"] == 1500


def _console_vs_kernel(rate: float) -> tuple[float, float]:
    """Max |x| difference [m] between a console run at ``rate`` and the offline kernel fed the
    console's recorded operator force (held over each tick) and the same delays; and the stroke."""
    from bilateral.sim.run import simulate

    loop = ConsoleLoop(load_scenario("paper-s1"), rate)
    loop.start_recording()
    ticks = round(3.0 * rate)
    _drive(loop, ticks, start=round(0.1 * rate), stop=round(0.9 * rate))
    record = loop.split_record(loop.stop_recording())
    t = record["local"]["t"]
    op = np.stack([record["local"]["operator_fx"], record["local"]["operator_fy"]], axis=1)
    pts: dict[int, list] = {0: [], 1: []}  # held over each tick: a jump at every change
    for k in range(t.size):
        for a in range(2):
            pts[a] += [[float(t[k]), float(op[k, a])], [float(t[k] + loop.h * (1 - 1e-9)), float(op[k, a])]]
    sc = console_scenario(load_scenario("paper-s1")).with_changes({
        "duration": float(t[-1]), "solver.record_every": 0.01,
        "operator.x": {"kind": "piecewise-linear", "points": pts[0]},
        "operator.y": {"kind": "piecewise-linear", "points": pts[1]}})
    tr = simulate(sc, progress=False).trajectory
    xl = np.interp(tr.t, t, record["local"]["local_x"])
    xr = np.interp(tr.t, t, record["remote"]["remote_x"])
    err = max(np.max(np.abs(tr["local_x"] - xl)), np.max(np.abs(tr["remote_x"] - xr)))
    return float(err), float(np.ptp(xl))


@pytest.mark.slow
def test_the_console_loop_follows_the_offline_kernel_with_the_same_operator_input():
    """The offline kernel (adaptive, continuous delay line) fed the console's force record and
    delays, against the console's sides (torque held over each tick, delays read from the tick
    history): the difference is the zero-order hold's, first order in the tick (halves with it)."""
    err_1k, stroke = _console_vs_kernel(1000.0)
    err_2k, _ = _console_vs_kernel(2000.0)
    assert stroke > 0.3  # the push moved the arm a long way
    assert err_1k < 1.5e-3  # 0.9 mm over a ~0.8 m stroke at 1 kHz
    assert err_2k < 0.6 * err_1k


def test_settings_change_gains_and_delays_live_and_are_validated():
    loop = ConsoleLoop(load_scenario("paper-s1"))
    new = ConsoleSettings(0.3, 0.1, loop.settings.delay_frequency, 3.0, 2.0, 7.0)
    sc = loop.apply(new)
    assert sc.controller.phi == (3.0, 3.0) and sc.controller.sigma_remote == (7.0, 7.0, 7.0)
    assert loop.delay(0.0) == pytest.approx(0.3)
    assert np.all(loop.local._phi == 3.0) and np.all(loop.remote._sigma == 7.0)
    with pytest.raises(ValueError, match="amplitude"):
        loop.apply(ConsoleSettings(0.1, 0.2, 1.0, 2.0, 2.0, 2.0))


def test_a_urdf_console_run_in_3d_replays_to_round_off(tmp_path):
    """panda-wall: the haptic arm and the Panda through Pinocchio, a 3-D drag, the table."""
    pytest.importorskip("pinocchio")
    loop = ConsoleLoop(load_scenario("panda-wall"))
    loop.start_recording()
    for k in range(800):
        loop.tick(None if not 50 <= k < 600 else loop.local.robot.X + np.array([0.04, 0.0, 0.02]))
    frame = loop.frame()
    assert frame["dim"] == 3 and len(frame["remote"]["points"]) == 8 and len(frame["remote"]["points"][0]) == 3
    assert frame["wall"]["normal"] == [0.0, 0.0, 1.0] and np.isfinite(frame["V"])
    out = loop.record_to(loop.stop_recording(), tmp_path / "rec")
    for side in ("local", "remote"):
        _, cols, states = replay_node(out / side)
        assert f"{side}_peer_z" in cols
        recorded = joint_states(cols, side)
        assert np.max(np.abs(states - recorded)) <= 1e-12
    with pytest.raises(ValueError, match="3 coordinates"):
        loop.tick([0.1, 0.2])
    # the scenario's own per-joint gains: the Panda's wrist damping is slower than a 1 kHz tick
    # (h lambda = 0.16), no warning; the same sigma on every joint (20) would ring (3.07)
    assert loop.warnings == []
    s = loop.settings
    loop.apply(ConsoleSettings(s.delay_offset, s.delay_amplitude, s.delay_frequency, s.phi, s.sigma_local, 200.0))
    assert loop.warnings and "remote: the fastest damping mode" in loop.warnings[0]


# ----------------------------------------------------------------------------- messages
def test_valid_messages_parse():
    m = parse_message('{"type": "drag", "id": 3, "target": [0.1, -0.2], "sent": 12.5}')
    assert m.type == "drag" and m.fields == {"id": 3, "target": (0.1, -0.2), "sent": 12.5}
    assert parse_message('{"type": "drag", "id": 4, "target": null}').fields["target"] is None
    s = parse_message(json.dumps({"type": "settings", "delay_offset": 0.2, "delay_amplitude": 0.1, "phi": 2,
                                  "sigma_local": 1.5, "sigma_remote": 6}))
    assert s.fields["phi"] == 2.0
    chosen = parse_message('{"type": "scenario", "name": "paper-s2"}', ("paper-s1", "paper-s2"))
    assert chosen.fields["name"] == "paper-s2"


@pytest.mark.parametrize("text, match", [
    ("[1, 2]", "expected a JSON object"),
    ("{", "not JSON"),
    ('{"type": "drag", "id": 1, "target": [NaN, 0]}', "NaN"),
    ('{"type": "drag", "id": 1, "target": [1e400, 0]}', "finite"),
    ('{"type": "drag", "id": true, "target": null}', "id"),
    ('{"type": "drag", "id": 1, "target": [0, 0], "evil": 1}', "unknown field"),
    ('{"type": "drag", "id": 1, "target": [99, 0]}', "target"),
    ('{"type": "launch"}', "type"),
    ('{"type": "settings", "delay_offset": 0.1, "delay_amplitude": 0.2, "phi": 1, "sigma_local": 1, '
     '"sigma_remote": 1}', "at most delay_offset"),
    ('{"type": "settings", "delay_offset": 0.1, "delay_amplitude": 0.0, "phi": "2", "sigma_local": 1, '
     '"sigma_remote": 1}', "phi"),
    ('{"type": "scenario", "name": "../../etc/passwd"}', "name"),
    ('{"type": "record", "action": "erase"}', "action"),
])
def test_bad_messages_are_refused_naming_the_field(text, match):
    with pytest.raises(MessageError, match=match):
        parse_message(text, ("paper-s1",))


def test_oversized_messages_are_refused():
    with pytest.raises(MessageError, match="longer than"):
        parse_message('{"type": "pause", "x": "' + "a" * MAX_MESSAGE_BYTES + '"}')


json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                           lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                                         max_size=5), max_leaves=12)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(value=json_values, kind=st.sampled_from(["drag", "settings", "scenario", "record", "pause", "x"]))
def test_any_message_either_parses_or_raises_message_error(value, kind):
    data = value if not isinstance(value, dict) else {"type": kind, **value}
    try:
        text = json.dumps(data, allow_nan=True)
    except (TypeError, ValueError):
        return
    try:
        m = parse_message(text, ("paper-s1",))
    except MessageError:
        return
    assert m.type in ("drag", "settings", "scenario", "record", "pause", "resume", "reset")


@settings(max_examples=200, deadline=None)
@given(raw=st.binary(max_size=64))
def test_arbitrary_bytes_never_crash_the_parser(raw):
    with contextlib.suppress(MessageError):
        parse_message(raw)


# ----------------------------------------------------------------------------- the server
pytest.importorskip("starlette")
pytest.importorskip("httpx2")
from starlette.testclient import TestClient  # noqa: E402
from starlette.websockets import WebSocketDisconnect  # noqa: E402

from bilateral.console.server import build_console, is_loopback, make_app, serve  # noqa: E402


@pytest.fixture()
def served(tmp_path):
    app = build_console(load_scenario("paper-s1"), 500.0, tmp_path / "records")
    app.console.start()
    try:
        with TestClient(make_app(app)) as client:
            yield app, client
    finally:
        app.console.stop()


def _wait_frame(ws, timeout=5.0, predicate=lambda m: True):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = json.loads(ws.receive_text())
        if m["type"] == "frame" and predicate(m):
            return m
    raise AssertionError("no matching frame")


ORIGIN = {"origin": "http://testserver"}


def test_the_page_and_the_state_need_the_token(served):
    app, client = served
    assert client.get("/").status_code == 403
    assert client.get("/?token=wrong").status_code == 403
    page = client.get(f"/?token={app.token}")
    assert page.status_code == 200 and "bilateral console" in page.text
    assert "connect-src" in page.headers["content-security-policy"]
    assert client.get("/state").status_code == 403
    assert client.get(f"/state?token={app.token}").json()["scenarios"][0] == "paper-s1"


def test_the_websocket_checks_token_and_origin(served):
    app, client = served
    for url, headers in ((f"/ws?token={app.token}", {"origin": "http://evil.example"}), ("/ws?token=no", ORIGIN),
                         (f"/ws?token={app.token}", {})):
        with pytest.raises(WebSocketDisconnect) as exc, client.websocket_connect(url, headers=headers) as ws:
            ws.receive_text()
        assert exc.value.code == 1008


@pytest.mark.slow
def test_operator_drags_the_robot_and_a_second_page_is_a_viewer(served):
    app, client = served
    with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as op:
        assert json.loads(op.receive_text()) == {"type": "hello", "role": "operator",
                                                 "scenarios": ["paper-s1", "paper-s2", "paper-s3", "panda-wall"]}
        first = _wait_frame(op)
        x0 = np.array(first["local"]["X"])
        with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as viewer:
            assert json.loads(viewer.receive_text())["role"] == "viewer"
            viewer.send_text(json.dumps({"type": "pause"}))
            assert json.loads(viewer.receive_text())["type"] in ("error", "frame")
        for i in range(40):
            op.send_text(json.dumps({"type": "drag", "id": i, "target": [float(x0[0]) + 0.15, float(x0[1])]}))
            time.sleep(0.01)
        moved = _wait_frame(op, predicate=lambda m: m["local"]["X"][0] > x0[0] + 0.01)
        assert moved["operator_force"][0] > 0 and moved["role"] == "operator"
        op.send_text(json.dumps({"type": "drag", "id": 99, "target": None}))
        released = _wait_frame(op, predicate=lambda m: m["input_id"] == 99)
        assert released["operator_force"] == [0.0, 0.0]


def test_a_hostile_message_closes_that_connection_not_the_server(served):
    app, client = served
    with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as ws:
        ws.receive_text()
        ws.send_text('{"type": "drag", "id": 1, "target": ["__import__(\'os\')", 0]}')
        with pytest.raises(WebSocketDisconnect) as exc:
            for _ in range(200):
                ws.receive_text()
        assert exc.value.code == 1008
    # the server lives on, and the operator's seat is free again
    with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as ws:
        assert json.loads(ws.receive_text())["role"] == "operator"
        assert _wait_frame(ws)["t"] > 0


@pytest.mark.slow
def test_settings_update_the_verdict_and_recording_downloads(served):
    app, client = served
    with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as ws:
        ws.receive_text()
        first = _wait_frame(ws)["verdict"]
        # the verdict is on the loop the console runs, sampled at its 500 Hz: paper-s1's gains fail
        # (ZOH) there (h lambda = 2.9), though the continuous controller is certified
        assert first["rate"] == 500.0 and first["continuous_holds"] and not first["holds"]
        assert "(ZOH) remote" in first["failing"]
        tuned, _ = tune(load_scenario("paper-s1"), rate=500.0)  # gains for that loop: certified
        c = tuned.controller
        ws.send_text(json.dumps({"type": "settings", "delay_offset": 0.1, "delay_amplitude": 0.1, "phi": c.phi[0],
                                 "sigma_local": c.sigma_local[0], "sigma_remote": c.sigma_remote[0]}))
        assert _wait_frame(ws, predicate=lambda m: m["settings"]["phi"] == c.phi[0])["verdict"]["holds"]
        ws.send_text(json.dumps({"type": "settings", "delay_offset": 0.2, "delay_amplitude": 0.1, "phi": 15.0,
                                 "sigma_local": 1.0, "sigma_remote": 1.0}))
        bad = _wait_frame(ws, predicate=lambda m: m["settings"]["phi"] == 15.0)
        assert not bad["verdict"]["holds"] and "(31) local" in bad["verdict"]["failing"]
        ws.send_text(json.dumps({"type": "record", "action": "start"}))
        _wait_frame(ws, predicate=lambda m: m["recording"])
        time.sleep(0.3)
        ws.send_text(json.dumps({"type": "record", "action": "stop"}))
        reply = None
        for _ in range(200):
            m = json.loads(ws.receive_text())
            if m["type"] == "recorded":
                reply = m
                break
        assert reply is not None and reply["ticks"] > 50
    zipped = client.get(f"/download/{reply['name']}?token={app.token}")
    assert zipped.status_code == 200 and zipped.headers["content-type"] == "application/zip"
    assert client.get(f"/download/..%2F..%2Fetc?token={app.token}").status_code == 404
    import io
    import zipfile
    names = zipfile.ZipFile(io.BytesIO(zipped.content)).namelist()
    assert f"{reply['name']}/local/trajectory.parquet" in names and f"{reply['name']}/remote/summary.json" in names


@pytest.mark.slow
def test_with_no_client_the_loop_keeps_time_and_the_force_is_zero(served):
    app, _ = served
    end = time.monotonic() + 2.0
    while app.console.latest_frame()[1] is None and time.monotonic() < end:
        time.sleep(0.01)
    t0 = app.console.latest_frame()[1]["t"]
    time.sleep(0.5)
    frame = app.console.latest_frame()[1]
    assert frame["t"] - t0 == pytest.approx(0.5, abs=0.15)  # real time, no client needed
    assert frame["operator_force"] == [0.0, 0.0]


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("192.0.2.1") and not is_loopback("0.0.0.0")


def test_the_cli_refuses_a_non_loopback_bind_without_the_flag_and_half_a_network_setup(capsys):
    from bilateral.cli import EXIT_USAGE, main

    assert main(["console", "paper-s1", "--bind", "192.0.2.1:8765"]) == EXIT_USAGE
    assert "--allow-remote" in capsys.readouterr().err
    assert main(["console", "paper-s1", "--peer", "127.0.0.1:9101"]) == EXIT_USAGE
    assert "go together" in capsys.readouterr().err
    assert main(["console", "paper-s1", "--rate", "5"]) == EXIT_USAGE


@pytest.mark.slow
def test_bilateral_report_draws_a_console_recording(tmp_path):
    from bilateral.cli import main

    loop = ConsoleLoop(load_scenario("paper-s1"))
    loop.start_recording()
    _drive(loop, 600, start=50, stop=400)
    out = loop.record_to(loop.stop_recording(), tmp_path / "rec")
    assert main(["report", str(out / "local"), str(out / "remote"), "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "summary.json").exists()
    # a run's own drawers read the live records (the one schema), then the live pair's own figures
    assert {p.name for p in (tmp_path / "report").glob("*.png")} == {
        "positions.png", "torques.png", "operator_force.png", "position_error.png", "packet_age.png", "lateness.png"}


# ------------------------------------------------------------- the loop thread and the server under hostile use
def _wait(predicate, timeout: float = 10.0, what: str = "the condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.slow
def test_a_failing_tick_is_reported_counted_and_the_loop_goes_on(capfd):
    console = RealTimeConsole(ConsoleLoop(load_scenario("paper-s1"), 500.0))
    console.start()
    try:
        _wait(lambda: console.latest_frame()[1] is not None, what="a first frame")
        console.set_input([0.3], 7)  # past the page's validation: the tick raises
        frame = _wait(lambda: (f := console.latest_frame()[1]) is not None and f["loop_errors"] and f,
                      what="a frame counting the error")
        t_error = frame["t"]
        assert "ValueError" in frame["last_error"] and "expected 2 coordinates" in frame["last_error"]
        later = _wait(lambda: (f := console.latest_frame()[1])["t"] > t_error + 0.3 and f, what="the loop going on")
        assert console._thread.is_alive()
        assert later["loop_errors"] == 1  # the bad input was released: tried once, not every tick
        assert later["target"] is None and later["operator_force"] == [0.0, 0.0]
        console.set_input(np.array(later["local"]["X"]) + np.array([0.1, 0.0]), 8)  # a good drag works again
        pushed = _wait(lambda: (f := console.latest_frame()[1])["operator_force"][0] > 0.1 and f, what="a push")
        assert pushed["loop_errors"] == 1
    finally:
        console.stop()
    err = capfd.readouterr().err
    assert "the real-time loop's tick" in err and "expected 2 coordinates" in err and "input released" in err


def _receive(ws, predicate, count: int = 600, what: str = "a message"):
    for _ in range(count):
        m = json.loads(ws.receive_text())
        if predicate(m):
            return m
    raise AssertionError(f"no {what} in {count} messages")


@pytest.mark.slow
def test_a_drag_of_the_wrong_dimension_is_refused_to_that_page_and_the_loop_goes_on(served):
    app, client = served
    with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as ws:
        ws.receive_text()
        ws.send_text(json.dumps({"type": "drag", "id": 1, "target": [0.3, 0.1, 0.2]}))
        error = _receive(ws, lambda m: m["type"] == "error", what="an error")
        assert "target = [0.3, 0.1, 0.2]: expected 2 coordinates [x, y]" in error["text"]
        first = _receive(ws, lambda m: m["type"] == "frame", what="a frame")
        x0 = first["local"]["X"]
        for i in range(30):  # the same connection still drives
            ws.send_text(json.dumps({"type": "drag", "id": 2 + i, "target": [x0[0] + 0.15, x0[1]]}))
            time.sleep(0.01)
        pushed = _receive(ws, lambda m: m["type"] == "frame" and m["operator_force"][0] > 0.1, what="a push")
        assert pushed["loop_errors"] == 0 and pushed["t"] > first["t"]


@pytest.mark.slow
def test_switching_to_a_3d_scene_while_dragging_keeps_the_loop_alive(served):
    pytest.importorskip("pinocchio")
    app, client = served
    with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as ws:
        ws.receive_text()
        x0 = _receive(ws, lambda m: m["type"] == "frame")["local"]["X"]
        ws.send_text(json.dumps({"type": "drag", "id": 1, "target": [x0[0] + 0.1, x0[1]]}))
        _receive(ws, lambda m: m["type"] == "frame" and m["target"] is not None, what="a held drag")
        ws.send_text(json.dumps({"type": "scenario", "name": "panda-wall"}))  # the drag still held
        ws.send_text(json.dumps({"type": "drag", "id": 2, "target": [x0[0] + 0.1, x0[1]]}))  # a stale 2-D drag
        # (read from the loop, not the socket: a dead loop sends nothing, and the test must fail, not wait)
        in_3d = _wait(lambda: (f := app.console.latest_frame()[1])["dim"] == 3 and f, timeout=240.0,
                      what="a 3-D frame")
        later = _wait(lambda: (f := app.console.latest_frame()[1])["t"] > in_3d["t"] + 0.3 and f,
                      what="the 3-D loop going on")
        assert later["loop_errors"] == 0 and later["target"] is None and later["operator_force"] == [0.0, 0.0, 0.0]
        assert app.console._thread.is_alive()


@pytest.mark.slow
def test_an_unwritable_record_folder_keeps_the_rows_and_the_connection(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where the record folder's parent should be\n")
    app = build_console(load_scenario("paper-s1"), 500.0, blocker / "records")
    app.console.start()
    try:
        with TestClient(make_app(app)) as client, client.websocket_connect(f"/ws?token={app.token}",
                                                                           headers=ORIGIN) as ws:
            ws.receive_text()
            ws.send_text(json.dumps({"type": "record", "action": "start"}))
            _receive(ws, lambda m: m["type"] == "frame" and m["recording"], what="a recording frame")
            time.sleep(0.3)
            ws.send_text(json.dumps({"type": "record", "action": "stop"}))
            error = _receive(ws, lambda m: m["type"] == "error", what="the write error")
            assert str(blocker / "records") in error["text"] and "NotADirectoryError" in error["text"]
            assert len(app.unsaved) == 1
            ticks = app.unsaved[0][0].shape[0]
            assert ticks > 50 and f"its {ticks} recorded ticks are kept" in error["text"]
            frame = _receive(ws, lambda m: m["type"] == "frame" and not m["recording"], what="a frame after the error")
            assert frame["loop_errors"] == 0
            blocker.unlink()  # the folder made writable: the next stop writes the kept rows
            ws.send_text(json.dumps({"type": "record", "action": "stop"}))
            done = _receive(ws, lambda m: m["type"] == "recorded", what="the written recording")
            assert done["ticks"] == ticks and app.unsaved == []
            assert (Path(done["folder"]) / "local" / "trajectory.parquet").exists()
    finally:
        app.console.stop()


@pytest.mark.slow
def test_a_viewer_becomes_the_operator_when_the_operator_leaves(served):
    app, client = served
    # the operator first, two viewers; the operator leaves: the longest-connected viewer drives
    with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as op:
        assert json.loads(op.receive_text())["role"] == "operator"
        with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as viewer:
            assert json.loads(viewer.receive_text())["role"] == "viewer"
            with client.websocket_connect(f"/ws?token={app.token}", headers=ORIGIN) as third:
                assert json.loads(third.receive_text())["role"] == "viewer"
                op.close()
                told = _receive(viewer, lambda m: m["type"] == "role", what="the role message")
                assert told == {"type": "role", "role": "operator"}
                x0 = _receive(viewer, lambda m: m["type"] == "frame")["local"]["X"]
                for i in range(30):
                    viewer.send_text(json.dumps({"type": "drag", "id": 1 + i, "target": [x0[0] + 0.15, x0[1]]}))
                    time.sleep(0.01)
                pushed = _receive(viewer, lambda m: m["type"] == "frame" and m["operator_force"][0] > 0.1,
                                  what="the new operator's push")
                assert pushed["role"] == "operator"
                assert _receive(third, lambda m: m["type"] == "frame")["role"] == "viewer"


def test_the_script_needs_the_token_and_the_page_loads_it_with_it(served):
    app, client = served
    assert client.get("/console.js").status_code == 403
    assert client.get("/console.js?token=wrong").status_code == 403
    script = client.get(f"/console.js?token={app.token}")
    assert script.status_code == 200 and script.headers["content-type"].startswith("application/javascript")
    page = client.get(f"/?token={app.token}")
    assert f'<script src="/console.js?token={app.token}"></script>' in page.text
    policy = page.headers["content-security-policy"]
    assert "default-src 'self'" in policy and "script-src" not in policy  # 'self' matches the query too


def test_the_sliders_do_not_quantise_the_gains():
    from html.parser import HTMLParser
    from importlib import resources

    ranges: dict[str, dict] = {}

    class Sliders(HTMLParser):
        def handle_starttag(self, tag, attrs):
            a = dict(attrs)
            if tag == "input" and a.get("type") == "range":
                ranges[a["id"]] = a

    Sliders().feed(resources.files("bilateral.console").joinpath("static/console.html").read_text())
    assert set(ranges) == {"delay_offset", "delay_amplitude", "phi", "sigma_local", "sigma_remote"}
    assert all(a["step"] == "any" for a in ranges.values()), {k: a["step"] for k, a in ranges.items()}
    script = resources.files("bilateral.console").joinpath("static/console.js").read_text()
    assert "toFixed(3)" not in script  # the value shown is not rounded to three decimals


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_calls_ready_once_the_server_listens(tmp_path):
    pytest.importorskip("uvicorn")
    app = build_console(load_scenario("paper-s1"), 200.0, tmp_path / "records")
    port = _free_port()
    seen: dict = {}

    def ready(server):
        try:  # what a person or a script does with the printed URL: open it at once
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            seen["connected"] = True
        except OSError as exc:
            seen["connected"] = exc
        seen["server"] = server

    thread = threading.Thread(target=serve, args=(app, "127.0.0.1", port, ready), daemon=True)
    thread.start()
    try:
        _wait(lambda: "server" in seen, what="ready()")
        assert seen["connected"] is True
    finally:
        if "server" in seen:
            seen["server"].should_exit = True
        thread.join(timeout=10.0)
    assert not thread.is_alive()
