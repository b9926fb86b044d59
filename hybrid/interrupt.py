"""Stopping on SIGINT (Ctrl-C) and SIGTERM: cleanly, with one line.

:class:`StopSignals` is a context manager that turns both signals into an
:class:`Interrupted` exception, or, inside :meth:`StopSignals.deferred`,
into a request that the running loop reads once per step
(:attr:`StopSignals.pending`), so that a time step, a results block and a
video frame are never cut in half. A second signal while one is pending
stops at once. Handlers are installed only in the main thread (elsewhere the
guard does nothing) and the previous ones are restored on exit.

The command line exits with ``128 + signal number`` (130 for SIGINT, 143 for
SIGTERM), as shells do.
"""

from __future__ import annotations

import contextlib
import signal
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """A stop asked for by a signal (a BaseException, like KeyboardInterrupt,
    so that ``except Exception`` does not swallow it)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        self.name = signal.Signals(signum).name
        super().__init__(f"interrupted by {self.name}")

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


def exit_status(signame: str) -> int:
    """``128 + number`` of a signal named like ``"SIGINT"``."""
    return 128 + int(signal.Signals[signame])


class StopSignals:
    """See the module docstring."""

    def __init__(self):
        self.pending: str | None = None  # name of a signal received while deferred
        self._defer = 0
        self._old = None

    def _handle(self, signum, frame):
        if self._defer and self.pending is None:
            self.pending = signal.Signals(signum).name
            return
        raise Interrupted(signum)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.getsignal(s) for s in SIGNALS}
            for s in SIGNALS:
                signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        if self._old is not None:
            for s, h in self._old.items():
                signal.signal(s, h)
            self._old = None

    @contextlib.contextmanager
    def deferred(self):
        """Signals inside are recorded in :attr:`pending` instead of raised."""
        self._defer += 1
        try:
            yield self
        finally:
            self._defer -= 1
