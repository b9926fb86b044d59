"""Progress bars and diagnostics: what a person watching a long run reads.

:func:`bar` is a tqdm progress bar on stderr, shown only when stderr is a
terminal and the caller did not ask for quiet (``--quiet``), so logs and
pipes stay clean. Diagnostics go through :mod:`logging` (logger names under
``hybrid``); the command line prints them on stderr (INFO, or WARNING with
``--quiet``), a library user configures logging as usual.
"""

from __future__ import annotations

import logging
import sys

log = logging.getLogger("hybrid")


def bar(total: int, desc: str, unit: str = "it", enabled: bool = True):
    """A tqdm bar over ``total`` items (a no-op off a terminal or when not ``enabled``)."""
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                dynamic_ncols=True, disable=None if enabled else True)


def each(items, desc: str, unit: str = "it", enabled: bool = True):
    """Iterate over ``items`` (a sequence) with a :func:`bar`."""
    with bar(len(items), desc, unit, enabled) as pb:
        for x in items:
            yield x
            pb.update()


class _Stderr(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is when a record comes (a
    notebook or a test that swaps it keeps getting the lines)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def setup_cli_logging(quiet: bool = False) -> None:
    """Log records of ``hybrid`` to stderr as plain lines (``hybrid: message``)."""
    handler = _Stderr()
    handler.setFormatter(logging.Formatter("hybrid: %(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(logging.WARNING if quiet else logging.INFO)
    log.propagate = False
