"""Killing a running process at a chosen moment, for the tests of what survives a SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from typing import Callable


def kill_when(proc: subprocess.Popen, ready: Callable[[], bool], timeout: float, what: str) -> None:
    """SIGKILL `proc` once ready() holds (polled every 0.2 s) or `timeout` seconds have passed,
    and wait for it; it is an error if `proc` finished by itself first."""
    deadline = time.time() + timeout
    try:
        while time.time() < deadline and proc.poll() is None and not ready():
            time.sleep(0.2)
        assert proc.poll() is None, f"{what} finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
