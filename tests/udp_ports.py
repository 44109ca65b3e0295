"""Waiting for a process to bind a UDP port on loopback (shared by the live tests)."""

from __future__ import annotations

import socket
import time


def wait_until_bound(port: int, timeout: float = 120.0) -> None:
    """Return once some process has bound the UDP ``port`` on loopback; TimeoutError after
    ``timeout`` [s]."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return
        finally:
            probe.close()
        time.sleep(0.05)
    raise TimeoutError(f"nothing bound 127.0.0.1:{port}")
