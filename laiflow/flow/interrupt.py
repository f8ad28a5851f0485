"""Ctrl-C during a run: a KeyboardInterrupt, but never while native worker threads write into a call's arrays."""

from __future__ import annotations

import _thread
import contextlib
import signal
import sys
import threading
import time
from collections.abc import Iterator
from types import FrameType

__all__ = ["interrupt_after_native_joins"]

#: Methods of :class:`threading.Thread` the main thread waits in while it starts or joins one
#: (3.11: ``start`` waits on an Event, ``join`` in ``_wait_for_tstate_lock``).
_THREAD_WAITS = frozenset({"start", "join", "_wait_for_tstate_lock"})
#: Seconds between two looks at where the main thread is, while an interrupt waits.
_POLL_S = 0.005


def _starting_or_joining_daemon(frame: FrameType | None) -> bool:
    """Whether the main thread, at ``frame``, waits in starting or joining a daemon thread."""
    while frame is not None and frame.f_code.co_filename == threading.__file__:
        if frame.f_code.co_name in _THREAD_WAITS:
            thread = frame.f_locals.get("self")
            if isinstance(thread, threading.Thread) and thread.daemon:
                return True
        frame = frame.f_back
    return False


class _Handler:
    """The SIGINT handler of :func:`interrupt_after_native_joins` (one per run)."""

    def __init__(self) -> None:
        self.waiting = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if self.waiting or not _starting_or_joining_daemon(frame):  # a second Ctrl-C while one waits: at once
            raise KeyboardInterrupt
        self.waiting = True
        threading.Thread(target=self._redeliver, args=(signum,), name="laiflow-interrupt", daemon=True).start()

    def _redeliver(self, signum: int) -> None:
        main = threading.main_thread().ident or 0
        while True:
            time.sleep(_POLL_S)
            frame = sys._current_frames().get(main)  # where the main thread is now
            if frame is None:
                return
            if not _starting_or_joining_daemon(frame):
                break
        self.waiting = False
        _thread.interrupt_main(signal.Signals(signum))


@contextlib.contextmanager
def interrupt_after_native_joins() -> Iterator[None]:
    """Within the block, Ctrl-C waits while the main thread starts or joins daemon threads.

    Native code that splits its work over daemon threads started and joined from Python,
    as SciPy's ``cKDTree.query(..., workers=-1)`` does, frees its output arrays when a
    KeyboardInterrupt lands there while the threads still write into them (a crash at
    exit, or a corrupt heap in a notebook). Within the block, SIGINT that finds the main
    thread in :meth:`threading.Thread.start` or :meth:`~threading.Thread.join` of a daemon
    thread is delivered again (``_thread.interrupt_main``) once the main thread is out of
    them (looked at every 5 ms): after the call's threads, not within them. Anywhere else,
    and at a second Ctrl-C while one waits, it raises KeyboardInterrupt at once, as
    Python's own handler does.

    A no-op off the main thread and where SIGINT has another handler than Python's
    default (ignored in a background job, or a host's own handler).
    """
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return
    previous = signal.signal(signal.SIGINT, _Handler())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
