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

A tick that raises does not end the thread: the error is written to stderr (its first occurrence
and then at most once a second), counted (``loop_errors`` in every frame, with ``last_error``, its
text), the held input is released (a bad drag target is not tried again) and the loop goes on
with the next tick. :meth:`RealTimeConsole.switch_to` changes the loop (another scenario) between
two ticks and drops the held input with it: a target of the old task space never reaches the new
loop.
"""

from __future__ import annotations

import contextlib
import queue
import sys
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
        self.loop_errors = 0  # ticks that raised (each reported and recovered from)
        self.last_error: str | None = None
        self._error_logged_at = -1e9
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

    def release_input(self) -> None:
        """Drop the held drag target (the operator force is zero from the next tick)."""
        with self._lock:
            _, _, input_id, sent = self._input
            self._input = (None, time.monotonic(), input_id, sent)

    def switch_to(self, loop: ConsoleLoop) -> None:
        """Run ``loop`` from the next tick on, with no held input (call on the loop thread, e.g.
        through :meth:`submit`: a held 2-D target would not fit a 3-D scene)."""
        self.loop = loop
        self.release_input()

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
                     input_received_at=received, published_at=time.monotonic(), skips=self.skips,
                     loop_errors=self.loop_errors, last_error=self.last_error)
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
            try:
                self.loop.tick(target)
                if self.loop.recording:
                    self.lateness.append(late)
                ticks += 1
                if ticks % self.frame_every == 0:
                    self._publish(input_id, received, sent)
            except Exception as exc:  # noqa: BLE001 - reported and recovered from: the loop must not die
                self._recover(exc)
            deadline += h

    def _recover(self, exc: Exception) -> None:
        """After a tick raised ``exc``: count it, keep its text for the frames, report it on stderr
        (the first, then at most once a second), release the held input and publish a frame."""
        self.loop_errors += 1
        self.last_error = f"{type(exc).__name__}: {exc}"
        now = time.monotonic()
        if self.loop_errors == 1 or now - self._error_logged_at >= 1.0:
            self._error_logged_at = now
            print(f"bilateral console: the real-time loop's tick {self.loop.k} failed ({self.last_error}); "
                  f"input released, the loop goes on ({self.loop_errors} failed tick(s) so far)",
                  file=sys.stderr, flush=True)
        self.release_input()
        with self._lock:
            _, received, input_id, sent = self._input
        with contextlib.suppress(Exception):  # a frame that cannot be drawn: the next tick tries again
            self._publish(input_id, received, sent)
