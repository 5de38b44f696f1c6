"""Ctrl-C in long runs: the first one stops the run where its work is whole (a finished episode,
a finished update), keeps that and says what was kept; a second one aborts at once.

    with stop_requests() as stop:
        for it in range(n):
            update()
            stop.keeping = True
            if stop.requested:
                break

A run that stopped raises Interrupted, whose message says what was kept and what running the
same command again does. Both are KeyboardInterrupts, so code that does not know them still
treats them as Ctrl-C.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from types import FrameType
from typing import Any, Iterator


class Interrupted(KeyboardInterrupt):
    """The first Ctrl-C stopped a run; str() says what was kept and what a rerun does."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "interrupted"


class Aborted(KeyboardInterrupt):
    """A second Ctrl-C: the work the first one was saving is abandoned at once."""

    def __str__(self) -> str:
        return "aborted by a second Ctrl-C; only what was already committed or saved is kept"


def _abort(signum: int, frame: FrameType | None) -> None:
    signal.signal(signal.SIGINT, signal.default_int_handler)  # a third Ctrl-C: Python's own
    raise Aborted()


def _first(signum: int, frame: FrameType | None) -> None:
    signal.signal(signal.SIGINT, _abort)
    raise KeyboardInterrupt()


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def install() -> None:
    """From now on the first Ctrl-C is a KeyboardInterrupt and the second an Aborted, raised
    while the first one's clean-up (committing, saving) runs. A Ctrl-C that was ignored when
    the process started (a background job, nohup) stays ignored."""
    if _in_main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _first)


class StopRequest:
    """Set by the first Ctrl-C inside stop_requests(); the loop reads `requested` where its work
    is whole. Until the loop sets `keeping` (it has finished something worth keeping), a
    Ctrl-C raises KeyboardInterrupt at once instead: nothing would be kept by waiting."""

    def __init__(self) -> None:
        self.requested = False
        self.keeping = False
        self.seen = False

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.seen = True
        signal.signal(signal.SIGINT, _abort)
        if not self.keeping:
            raise KeyboardInterrupt()
        self.requested = True


@contextlib.contextmanager
def stop_requests() -> Iterator[StopRequest]:
    """Within the block the first Ctrl-C only sets `requested` once `keeping` is set (before,
    it raises KeyboardInterrupt), and a second one raises Aborted;
    outside the main thread, or where Ctrl-C is ignored, `requested` stays False. After a
    Ctrl-C the second-Ctrl-C handler stays, so that saving what was kept can be aborted."""
    stop = StopRequest()
    previous: Any = signal.getsignal(signal.SIGINT) if _in_main_thread() else None
    if previous is None or previous is signal.SIG_IGN:
        yield stop
        return
    signal.signal(signal.SIGINT, stop._handle)
    try:
        yield stop
    finally:
        if not stop.seen:
            signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def whole() -> Iterator[None]:
    """A block that the first Ctrl-C does not cut in two (a batch's commit: its steps file
    written, its episodes file not yet): that Ctrl-C is raised as KeyboardInterrupt when the
    block ends; a second one still aborts at once."""
    with stop_requests() as stop:
        stop.keeping = True
        yield
    if stop.requested:
        raise KeyboardInterrupt()


def explain(exc: KeyboardInterrupt, what: str) -> KeyboardInterrupt:
    """The exception to raise for a Ctrl-C caught around a run: an Aborted as it is, else an
    Interrupted whose message is the caught one's (if it has one) followed by `what`."""
    if isinstance(exc, Aborted):
        return exc
    said = str(exc) if isinstance(exc, Interrupted) else ""
    return Interrupted(f"{said}; {what}" if said else what)
