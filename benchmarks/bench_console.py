"""Latency of the operator's console (issue: page input to server force, server step to page frame).

Starts ``bilateral console``'s server in this process (paper-s1, 1 kHz) and measures, on the
machine's monotonic clock (CLOCK_MONOTONIC, shared by the processes of one machine):

* a WebSocket client in this process (the ``websockets`` library) sending drag inputs at 100 Hz:
  **input -> server** (the server's receipt time minus the send time, both echoed in the frames)
  and **input -> force at the client** (until the first frame showing the force of that input:
  the operator's round trip); **server step -> client frame** (the frame's publication time to its
  receipt);
* with Debian's Chromium present, the page itself (Playwright): the round trip from the page's
  drag message to the frame that echoes it, and the gaps between frames, by the page's clock;
* the loop's tick lateness meanwhile (its real-time thread).

    .venv/bin/python benchmarks/bench_console.py [--seconds 10]

prints percentiles in ms; the results are recorded in benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import threading
import time

import numpy as np

from bilateral.config.scenario import load_scenario
from bilateral.console.server import build_console, serve


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pct(x) -> str:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return "no samples"
    return (f"p50 {np.percentile(x, 50):.2f}  p99 {np.percentile(x, 99):.2f}  max {x.max():.2f} ms "
            f"({x.size} samples)")


def python_client(port: int, token: str, seconds: float) -> dict:
    from websockets.sync.client import connect

    to_server, round_trip, to_client = [], [], []
    sent: dict[int, float] = {}
    with connect(f"ws://127.0.0.1:{port}/ws?token={token}", origin=f"http://127.0.0.1:{port}") as ws:
        json.loads(ws.recv())  # hello
        first = json.loads(ws.recv())
        x0 = first["local"]["X"]
        stop = time.monotonic() + seconds
        next_send, i, seen = time.monotonic(), 0, set()
        while time.monotonic() < stop:
            now = time.monotonic()
            if now >= next_send:
                i += 1
                target = [x0[0] + 0.05 * np.sin(0.5 * i / 100), *x0[1:]]
                sent[i] = time.monotonic()
                ws.send(json.dumps({"type": "drag", "id": i, "target": target, "sent": sent[i] * 1e3}))
                next_send += 0.01
            try:
                m = json.loads(ws.recv(timeout=max(0.0, next_send - time.monotonic())))
            except TimeoutError:
                continue
            got = time.monotonic()
            if m.get("type") != "frame":
                continue
            to_client.append((got - m["published_at"]) * 1e3)
            k = m["input_id"]
            if k in sent and k not in seen:
                seen.add(k)
                to_server.append((m["input_received_at"] - sent[k]) * 1e3)
                round_trip.append((got - sent[k]) * 1e3)
        ws.send(json.dumps({"type": "drag", "id": i + 1, "target": None}))
    return {"input -> server": to_server, "input -> force seen by the client (round trip)": round_trip,
            "server frame -> client": to_client}


def browser_client(url: str, seconds: float) -> dict | None:
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not os.path.exists(chromium):
        return None
    from playwright.sync_api import sync_playwright

    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync"]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=flags, headless=True)
        page = browser.new_context(bypass_csp=True).new_page()
        page.goto(url)
        page.wait_for_function("document.body.dataset.connected === 'true' && +document.body.dataset.t > 0.3")
        box = page.locator("#scene").bounding_box()
        ex = float(page.locator("#scene").get_attribute("data-ee-px"))
        ey = float(page.locator("#scene").get_attribute("data-ee-py"))
        page.mouse.move(box["x"] + ex, box["y"] + ey)
        page.mouse.down()
        end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < end:
            k += 1
            page.mouse.move(box["x"] + ex + 20 * np.sin(k / 20), box["y"] + ey)
            time.sleep(0.011)
        page.mouse.up()
        stats = page.evaluate("({rtts: window.consoleStats.rtts, gaps: window.consoleStats.frameGaps})")
        browser.close()
    return {"page drag -> echoing frame (page clock)": stats["rtts"], "gap between frames at the page": stats["gaps"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--scenario", default="paper-s1", help="e.g. panda-wall: the 3-D URDF scene")
    ap.add_argument("--rate", type=float, default=1000.0, help="ticks per second [Hz]")
    args = ap.parse_args()
    app = build_console(load_scenario(args.scenario), args.rate, "/tmp/bilateral-bench-console")
    port = _free_port()
    holder: dict = {}
    thread = threading.Thread(target=serve, args=(app, "127.0.0.1", port, lambda s: holder.setdefault("s", s)),
                              daemon=True)
    thread.start()
    for _ in range(200):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.05)
    app.console.submit(lambda loop: loop.start_recording())  # collects the tick lateness
    app.console.lateness = []
    results = python_client(port, app.token, args.seconds)
    late_python = np.array(app.console.lateness) * 1e3
    app.console.lateness = []
    browser = browser_client(f"http://127.0.0.1:{port}/?token={app.token}", args.seconds)
    late_browser = np.array(app.console.lateness) * 1e3
    holder["s"].should_exit = True
    thread.join(timeout=5)
    print(f"console latency, {args.scenario} at {args.rate:g} Hz, {args.seconds:g} s per client, "
          f"{os.cpu_count()} cores")
    for name, values in results.items():
        print(f"  {name:48s} {_pct(values)}")
    if browser is None:
        print("  (no Chromium: the page's own measurements skipped; apt-get install chromium)")
    else:
        for name, values in browser.items():
            print(f"  {name:48s} {_pct(values)}")
    print(f"  {'loop tick lateness, Python client':48s} {_pct(late_python)}")
    print(f"  {'loop tick lateness, Chromium on the same cores':48s} {_pct(late_browser)}")
    print(f"  loop thread scheduling: {app.console.scheduling[0]}; skips {app.console.skips}")


if __name__ == "__main__":
    main()
