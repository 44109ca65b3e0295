"""The console loop in real time: its own thread owns time, nothing else can block it.

:class:`RealTimeConsole` ticks a :class:`~bilateral.console.loop.ConsoleLoop` at its rate on the
monotonic clock. The web server talks to it only through thread-safe hand-offs:

* :meth:`RealTimeConsole.set_input` -- the newest drag target (a plain assignment under a lock;
  the loop reads it once per tick). An input older than ``input_timeout`` counts as released, so
  with no client, or a client that stopped sending, the operator force is zero;
* :meth:`RealTimeConsole.submit` -- a command (pause, settings, reset, record, scenario) run by the
  loop thread between two ticks; its result comes back through a ``concurrent.futures.Future``;
* :meth:`RealTimeConsole.latest_frame` -- the newest frame (published every ``1 / frame_rate``),
  which each client's sender takes when it is ready: a slow client gets fewer frames, the loop
  never waits for one.

A loop that falls more than :data:`MAX_BEHIND` behind (a stalled machine) skips ahead instead of
running to catch up, and counts it.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

import numpy as np

from bilateral.console.loop import ConsoleLoop

__all__ = ["MAX_BEHIND", "RealTimeConsole"]

#: how far behind its schedule the loop may fall before it skips ahead [s]
MAX_BEHIND = 0.1
#: the loop sleeps until this long before a deadline, then spins [s]
SPIN = 2e-4


class RealTimeConsole:
    """Runs ``loop`` in real time on a thread (see the module docstring)."""

    def __init__(self, loop: ConsoleLoop, frame_rate: float = 60.0, input_timeout: float = 0.5,
                 realtime: bool = True, start_at: float | None = None) -> None:
        self.loop = loop
        self.start_at = start_at  # the first tick's time on the monotonic clock (a live pair's common start)
        self.realtime = realtime
        self.scheduling: tuple = ("not started", None)
        self.frame_every = max(1, round(loop.rate / frame_rate))
        self.input_timeout = input_timeout
        self.paused = False
        self.skips = 0
        self._lock = threading.Lock()
        self._input: tuple[np.ndarray | None, float, int, float | None] = (None, -1e9, -1, None)
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._frame: dict | None = None
        self._frame_seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bilateral-console-loop", daemon=True)
        self.lateness: list[float] = []
        self.extra: dict[str, Any] = {}  # merged into every frame (e.g. the certificate's verdict)
        self.loop.frame()  # load the compiled helpers before the first real-time tick

    # -- hand-offs ----------------------------------------------------------------
    def set_input(self, target, input_id: int, sent: float | None = None) -> None:
        """The newest drag target [m] (None: released), with the page's id and clock [ms]."""
        with self._lock:
            point = None if target is None else np.asarray(target, dtype=float)
            self._input = (point, time.monotonic(), input_id, sent)

    def submit(self, command: Callable[[ConsoleLoop], Any]) -> Future:
        """Run ``command(loop)`` on the loop thread between two ticks."""
        future: Future = Future()
        self._commands.put((command, future))
        return future

    def latest_frame(self) -> tuple[int, dict | None]:
        with self._lock:
            return self._frame_seq, self._frame

    # -- lifecycle ----------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    # -- the loop -----------------------------------------------------------------
    def _run_commands(self) -> None:
        while True:
            try:
                command, future = self._commands.get_nowait()
            except queue.Empty:
                return
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(command(self.loop))
                except Exception as exc:  # noqa: BLE001 - the command's error goes back to its caller
                    future.set_exception(exc)

    def _publish(self, input_id: int, received: float, sent: float | None) -> None:
        frame = self.loop.frame()
        frame.update(self.extra)
        frame.update(paused=self.paused, recording=self.loop.recording, input_id=input_id, input_sent=sent,
                     input_received_at=received, published_at=time.monotonic(), skips=self.skips)
        with self._lock:
            self._frame_seq += 1
            self._frame = frame

    def _run(self) -> None:
        from bilateral.live.node import release_realtime, request_realtime

        self.scheduling = request_realtime(self.realtime)  # this thread only (Linux): the server's stay normal
        try:
            self._ticks()
        finally:
            release_realtime(self.scheduling)

    def _ticks(self) -> None:
        h = self.loop.h
        deadline = time.monotonic() if self.start_at is None else self.start_at
        ticks = 0
        while not self._stop.is_set():
            self._run_commands()
            if self.paused:
                time.sleep(0.01)
                deadline = time.monotonic()
                with self._lock:
                    _, received, input_id, sent = self._input
                self._publish(input_id, received, sent)
                continue
            while (now := time.monotonic()) < deadline:
                if deadline - now > SPIN:
                    time.sleep(deadline - now - SPIN)
            late = now - deadline
            if late > MAX_BEHIND:
                self.skips += 1
                deadline = now
                late = 0.0
            with self._lock:
                target, received, input_id, sent = self._input
            if target is not None and now - received > self.input_timeout:
                target = None  # a page that stopped sending has let go
            self.loop.tick(target)
            if self.loop.recording:
                self.lateness.append(late)
            ticks += 1
            if ticks % self.frame_every == 0:
                self._publish(input_id, received, sent)
            deadline += h
