"""The console's web server: an ASGI app (Starlette, served by uvicorn) with one WebSocket.

Why Starlette + uvicorn: a small, typed ASGI toolkit whose WebSocket handling, routing and test
client are all the console needs; the simulation itself never runs in the server's event loop
but on the real-time thread of :mod:`bilateral.console.realtime`, so the server only moves
messages and frames.

Security: the app answers only requests that carry the per-launch token (``?token=...``, 32
random bytes from :mod:`secrets`, compared in constant time); the WebSocket also checks that its
``Origin`` is the page's own (same scheme, host and port as the request); every message from a
page goes through :func:`bilateral.console.messages.parse_message`, and a message that fails
closes *that* connection (code 1008) and nothing else -- except a drag target of the wrong
dimension for the scene running (a page a scenario switch overtook), which is refused with an
error message to that page. The first page connected is the operator; the others are viewers,
whose drags and commands are ignored (they are told so); when the operator leaves, the viewer
connected longest becomes the operator and is told so (a ``{"type": "role"}`` message; every
frame also carries the page's ``role``). ``bilateral console`` binds loopback unless told
otherwise.

Recordings: a recording that cannot be written (an unwritable ``--record-dir``) is kept in memory,
the page is told the folder and the reason, and the next ``stop`` tries again (a warning on stderr
at exit names what was never written).

Routes: ``/`` (the page), ``/console.js`` (the page's script; like every route, with the token),
``/state`` (the newest frame as JSON: for tests and scripts), ``/download/NAME`` (a recorded run
as a zip), ``/ws``.
"""

from __future__ import annotations

import asyncio
import hmac
import io
import json
import secrets
import sys
import threading
import time
import zipfile
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from bilateral.console.loop import ConsoleLoop, ConsoleSettings
from bilateral.console.messages import MessageError, TargetDimensionError, parse_message
from bilateral.console.realtime import RealTimeConsole
from bilateral.io.writers import _clean

__all__ = ["ConsoleApp", "make_app"]

#: frames per second sent to each page at most
SEND_RATE = 60.0
#: how often a page's sender looks for a new frame [s]
POLL = 0.002
#: the interpreter's thread switch interval while serving [s] (default 5 ms: the loop thread would
#: wait that long for the interpreter behind the server's JSON work)
SWITCH_INTERVAL = 2e-4


def _verdict(sc, rate: float) -> dict:
    """Theorem 1's verdict on the loop the console runs: sampled at ``rate`` [Hz]
    (``docs/sampled-loop.md``), and whether the continuous-time controller is certified too."""
    from bilateral.analysis.stability import certify

    cert = certify(sc, rate=rate)
    failing = [c.name for c in cert.conditions if c.required and not c.holds]
    return {"holds": bool(cert.holds), "text": cert.verdict, "failing": failing, "rate": float(rate),
            "continuous_holds": bool(certify(sc).holds)}


@dataclass
class ConsoleApp:
    """The state behind the app: the real-time console, the token, the scenarios a page may
    choose, where recordings go, and who is the operator."""

    console: RealTimeConsole
    scenarios: dict  # name -> Scenario
    record_dir: Path
    token: str = field(default_factory=lambda: secrets.token_urlsafe(32))
    operator: int | None = None  # id of the operator's connection
    recordings: dict = field(default_factory=dict)  # name -> folder
    #: recordings not written yet (the folder could not be written): (rows, lateness, loop), oldest first
    unsaved: list = field(default_factory=list)
    connected: list = field(default_factory=list)  # ids of the open connections, oldest first
    _next_id: int = 0

    def check_token(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    def new_connection(self) -> tuple[int, str]:
        self._next_id += 1
        self.connected.append(self._next_id)
        role = "operator" if self.operator is None else "viewer"
        if role == "operator":
            self.operator = self._next_id
        return self._next_id, role

    def role_of(self, cid: int) -> str:
        return "operator" if self.operator == cid else "viewer"

    def drop_connection(self, cid: int) -> None:
        """Forget connection ``cid``; if it was the operator's, the force is released and the
        oldest remaining connection, if any, becomes the operator."""
        if cid in self.connected:
            self.connected.remove(cid)
        if self.operator == cid:
            self.console.set_input(None, -1)  # the operator left: no force
            self.operator = self.connected[0] if self.connected else None

    def refresh_verdict(self) -> None:
        self.console.extra["verdict"] = _verdict(self.console.loop.sc, self.console.loop.rate)
        self.console.extra["settings"] = asdict(self.console.loop.settings)
        self.console.extra["scenario"] = self.console.loop.original.name


def _same_origin(websocket: WebSocket) -> bool:
    origin = websocket.headers.get("origin")
    host = websocket.headers.get("host")
    if origin is None or host is None:
        return False
    parts = urlsplit(origin)
    return parts.scheme in ("http", "https") and parts.netloc == host


async def _run_command(app: ConsoleApp, message) -> list[dict]:
    """Carry out a validated command on the loop thread; returns the replies for the page."""
    console = app.console
    kind, f = message.type, message.fields
    if kind == "pause":
        console.paused = True
    elif kind == "resume":
        console.paused = False
    elif kind == "reset":
        try:
            await asyncio.wrap_future(console.submit(lambda loop: loop.reset()))
        except ValueError as exc:
            return [{"type": "error", "text": str(exc)}]
    elif kind == "settings":
        def apply(loop: ConsoleLoop):
            if loop.recording:
                raise ValueError("settings are fixed while recording (a replay must reproduce the run): stop first")
            return loop.apply(ConsoleSettings(f["delay_offset"], f["delay_amplitude"], loop.settings.delay_frequency,
                                              f["phi"], f["sigma_local"], f["sigma_remote"]))
        try:
            await asyncio.wrap_future(console.submit(apply))
        except ValueError as exc:
            return [{"type": "error", "text": str(exc)}]
        app.refresh_verdict()
    elif kind == "scenario":
        sc = app.scenarios[f["name"]]
        current = console.loop
        if current.recording:
            return [{"type": "error", "text": "stop recording before choosing another scenario"}]

        def build() -> ConsoleLoop:  # models, plans and compiled code loaded here, off the real-time thread
            fresh = ConsoleLoop(sc, current.rate, current.coupling)
            fresh.frame()
            return fresh
        fresh = await asyncio.to_thread(build)

        def switch(loop: ConsoleLoop):
            if loop.recording:
                raise ValueError("stop recording before choosing another scenario")
            console.switch_to(fresh)  # the held drag (the old scene's task space) dropped with it
        try:
            await asyncio.wrap_future(console.submit(switch))
        except ValueError as exc:
            return [{"type": "error", "text": str(exc)}]
        app.refresh_verdict()
    elif kind == "record":
        if f["action"] == "start":
            def start(loop: ConsoleLoop):
                console.lateness = []
                loop.start_recording()
            await asyncio.wrap_future(console.submit(start))
        else:
            rows = await asyncio.wrap_future(console.submit(lambda loop: loop.stop_recording()))
            if rows is not None:
                app.unsaved.append((rows, np.array(console.lateness), console.loop))
            if not app.unsaved:
                return [{"type": "error", "text": "nothing recorded"}]
            return await _write_unsaved(app)
    return []


async def _write_unsaved(app: ConsoleApp) -> list[dict]:
    """Write the recordings not written yet, oldest first, until one fails: a reply per written
    recording, and for the one that failed an error naming its folder and the reason (it and
    the later ones stay in ``app.unsaved`` for the next ``stop``)."""
    replies: list[dict] = []
    while app.unsaved:
        rows, lateness, loop = app.unsaved[0]
        name = time.strftime("console-%Y%m%d-%H%M%S") + f"-{len(app.recordings) + 1}"
        folder = app.record_dir / name
        try:
            await asyncio.to_thread(loop.record_to, rows, folder, lateness)  # off the event loop and the loop thread
        except Exception as exc:  # noqa: BLE001 - an unwritable folder must not lose the rows or the connection
            ticks = sum(int(r.shape[0]) for r, _, _ in app.unsaved)
            replies.append({"type": "error", "folder": str(folder),
                            "text": f"could not write the recording to {folder}: {type(exc).__name__}: {exc}; "
                                    f"its {ticks} recorded ticks are kept and written at the next stop"})
            break
        app.unsaved.pop(0)
        app.recordings[name] = folder
        replies.append({"type": "recorded", "name": name, "ticks": int(rows.shape[0]), "folder": str(folder)})
    return replies


async def _sender(websocket: WebSocket, app: ConsoleApp, cid: int, role: str) -> None:
    """Send the newest frame to one page at most ``SEND_RATE`` times a second; a slow page gets
    fewer frames (the newest each time), and the loop never waits for it. The newest frame is
    looked for every :data:`POLL` seconds, so a frame leaves within ~2 ms of its publication.
    A change of the page's ``role`` (a viewer promoted when the operator leaves) is sent as a
    ``{"type": "role", "role": ...}`` message first."""
    last = -1
    period = 1.0 / SEND_RATE
    sent_at = -1.0
    try:
        while True:
            if (now_role := app.role_of(cid)) != role:
                role = now_role
                await websocket.send_text(json.dumps({"type": "role", "role": role}))
            seq, frame = app.console.latest_frame()
            if frame is not None and seq != last and time.monotonic() - sent_at >= 0.9 * period:
                last = seq
                sent_at = time.monotonic()
                # non-finite numbers become null: the page's JSON.parse takes no NaN
                await websocket.send_text(json.dumps(_clean(frame | {"type": "frame", "role": role}), allow_nan=False))
            await asyncio.sleep(POLL)
    except (WebSocketDisconnect, RuntimeError, OSError):
        return


def make_app(app: ConsoleApp) -> Starlette:
    """The Starlette application serving ``app``."""
    page = resources.files("bilateral.console").joinpath("static/console.html").read_text(encoding="utf-8")
    # the script is served with the token like every route: the page loads it with its own (a
    # token_urlsafe string, nothing to escape); the CSP's script source 'self' matches any query
    page = page.replace("/console.js?token=TOKEN", f"/console.js?token={app.token}")
    script = resources.files("bilateral.console").joinpath("static/console.js").read_text(encoding="utf-8")
    names = tuple(app.scenarios)

    async def index(request: Request) -> Response:
        if not app.check_token(request.query_params.get("token")):
            return PlainTextResponse("a valid ?token= is required (printed by bilateral console)", status_code=403)
        policy = "default-src 'self'; connect-src 'self' ws: wss:; style-src 'self' 'unsafe-inline'"
        return HTMLResponse(page, headers={"Cache-Control": "no-store", "X-Frame-Options": "DENY",
                                           "Content-Security-Policy": policy})

    async def js(request: Request) -> Response:
        if not app.check_token(request.query_params.get("token")):
            return PlainTextResponse("forbidden", status_code=403)
        return Response(script, media_type="application/javascript", headers={"Cache-Control": "no-store"})

    async def state(request: Request) -> Response:
        if not app.check_token(request.query_params.get("token")):
            return PlainTextResponse("forbidden", status_code=403)
        _, frame = app.console.latest_frame()
        return JSONResponse({"frame": _clean(frame), "scenarios": list(names), "recordings": sorted(app.recordings),
                             "operator_connected": app.operator is not None})

    async def download(request: Request) -> Response:
        if not app.check_token(request.query_params.get("token")):
            return PlainTextResponse("forbidden", status_code=403)
        name = request.path_params["name"]
        folder = app.recordings.get(name)  # a name the console made, never a path from the request
        if folder is None:
            return PlainTextResponse(f"no recording {name!r}", status_code=404)
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
            for path in sorted(Path(folder).rglob("*")):
                if path.is_file():
                    z.write(path, Path(name) / path.relative_to(folder))
        return Response(buffer.getvalue(), media_type="application/zip",
                        headers={"Content-Disposition": f'attachment; filename="{name}.zip"'})

    async def ws(websocket: WebSocket) -> None:
        if not app.check_token(websocket.query_params.get("token")) or not _same_origin(websocket):
            await websocket.close(code=1008)
            return
        await websocket.accept()
        cid, role = app.new_connection()
        try:
            await websocket.send_text(json.dumps({"type": "hello", "role": role, "scenarios": list(names)}))
        except (WebSocketDisconnect, RuntimeError):
            app.drop_connection(cid)
            return
        sender = asyncio.create_task(_sender(websocket, app, cid, role))
        try:
            while True:
                text = await websocket.receive_text()
                try:
                    message = parse_message(text, names, app.console.loop.sc.task_dim)
                except TargetDimensionError as exc:  # stale, not hostile: that page is told, nothing acts
                    await websocket.send_text(json.dumps({"type": "error", "text": str(exc)}))
                    continue
                except MessageError as exc:
                    await websocket.close(code=1008, reason=str(exc)[:120])
                    return
                if app.operator != cid:
                    await websocket.send_text(json.dumps({"type": "error", "text": "you are a viewer: another page "
                                                                                   "is the operator"}))
                    continue
                if message.type == "drag":
                    app.console.set_input(message.fields["target"], message.fields["id"], message.fields.get("sent"))
                    continue
                for reply in await _run_command(app, message):
                    await websocket.send_text(json.dumps(reply))
        except (WebSocketDisconnect, RuntimeError):
            pass
        except KeyError:  # a message that is not text (bytes frame)
            await websocket.close(code=1008)
        finally:
            sender.cancel()
            app.drop_connection(cid)

    routes = [Route("/", index), Route("/console.js", js), Route("/state", state),
              Route("/download/{name}", download), WebSocketRoute("/ws", ws)]
    return Starlette(routes=routes)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or address) is a loopback address."""
    import ipaddress
    import socket

    try:
        return all(ipaddress.ip_address(info[4][0]).is_loopback
                   for info in socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP))
    except (OSError, ValueError):
        return False


def build_console(sc, rate: float = 1000.0, record_dir: Path | str = "console-runs", network=None) -> ConsoleApp:
    """The console state for scenario ``sc`` (and the shipped planar scenarios as choices); with
    ``network`` (a :class:`bilateral.live.node.NodeConfig` of the local side) the console is the
    local node of a live pair: it performs the handshake with the remote node here (blocking until
    it answers) and the loop starts at the pair's common start."""
    from bilateral.config.scenario import load_scenario

    scenarios = {sc.name: sc}
    if network is not None:
        from bilateral.console.network import NetworkedConsoleLoop

        loop = NetworkedConsoleLoop(sc, network)
        start = loop.connect()
        console = RealTimeConsole(loop, start_at=start)
        app = ConsoleApp(console, scenarios, Path(record_dir))
        app.refresh_verdict()
        return app
    for name in ("paper-s1", "paper-s2", "paper-s3", "panda-wall"):
        try:
            scenarios.setdefault(name, load_scenario(name))
        except (ValueError, ImportError):  # panda-wall without Pinocchio installed
            continue
    console = RealTimeConsole(ConsoleLoop(sc, rate))
    app = ConsoleApp(console, scenarios, Path(record_dir))
    app.refresh_verdict()
    return app


def _call_when_listening(server, ready, poll: float = 0.005) -> threading.Thread:
    """A thread that calls ``ready(server)`` once ``server`` (a ``uvicorn.Server``) listens
    (``server.started``: uvicorn sets it after binding its sockets); never if the server stops
    first."""
    def watch() -> None:
        while not server.started:
            if server.should_exit:
                return
            time.sleep(poll)
        ready(server)

    thread = threading.Thread(target=watch, name="bilateral-console-ready", daemon=True)
    thread.start()
    return thread


def serve(app: ConsoleApp, host: str, port: int, ready=None) -> None:
    """Run the real-time loop and the web server until interrupted (or ``ready``'s server stops);
    ``ready(server)``, if given, is called with the ``uvicorn.Server`` once it listens (so a URL
    printed there opens at once), from a thread of its own."""
    import uvicorn

    config = uvicorn.Config(make_app(app), host=host, port=port, log_level="warning", ws_max_size=65536,
                            ws_ping_interval=None, lifespan="off")
    server = uvicorn.Server(config)
    previous = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    app.console.start()
    watcher = None if ready is None else _call_when_listening(server, ready)
    try:
        server.run()
    finally:
        if watcher is not None:
            server.should_exit = True  # a server that never listened: the watcher gives up
            watcher.join(timeout=1.0)
        app.console.stop()
        sys.setswitchinterval(previous)
        close = getattr(app.console.loop, "close", None)
        if close is not None:
            close()
        for rows, _, _ in app.unsaved:
            print(f"bilateral console: warning: a recording of {rows.shape[0]} ticks was never written "
                  f"(could not write to {app.record_dir})", file=sys.stderr)
