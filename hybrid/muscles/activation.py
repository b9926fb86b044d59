"""Activation schedules and the contraction they drive (eq. 4 as a rate in time).

The paper shrinks a contracting muscle's rest shapes by ``c = 0.998`` per
frame of 1 ms. Applied per step that would depend on the time step, so here
contraction is a rate (PAPER_NOTES section 5): while a muscle is active its
rest length is ``L(t) = L0 * c ** (A(t) / period)``, ``A(t)`` the time integral
of the activation level, never below ``floor * L0``. On release the rest
length returns to ``L0`` in step with the falling activation:
``L = L0 * (1 - (1 - f_rel) * a(t))``, ``f_rel`` the factor at release.
Everything is closed-form in ``t``, so any time step sees the same schedule.
"""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class Activation:
    """Activation level 0..1: 0 until ``start``, a linear ``ramp`` up to 1, ``hold``
    at 1, then a linear ``release`` back to 0. Times in s; ``hold = inf``
    never releases."""

    start: float = 0.0
    ramp: float = 0.05
    hold: float = math.inf
    release: float = 0.05

    def __post_init__(self):
        for name in ("start", "ramp", "hold", "release"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise ValueError(f"activation {name} must be a non-negative number of "
                                 f"seconds, got {v!r}")

    @property
    def release_start(self) -> float:
        return self.start + self.ramp + self.hold

    def level(self, t: float) -> float:
        if t <= self.start:
            return 0.0
        if t < self.start + self.ramp:
            return (t - self.start) / self.ramp
        if t <= self.release_start:
            return 1.0
        if self.release == 0 or t >= self.release_start + self.release:
            return 0.0
        return 1.0 - (t - self.release_start) / self.release

    def integral(self, t: float) -> float:
        """``A(t) = int_0^t level``, s (up to the release start)."""
        t = min(t, self.release_start)
        if t <= self.start:
            return 0.0
        if t < self.start + self.ramp:
            return 0.5 * (t - self.start) ** 2 / self.ramp
        return 0.5 * self.ramp + (t - self.start - self.ramp)


@dataclasses.dataclass(frozen=True)
class Contraction:
    """Eq. (4)'s factor as a rate: ``c`` per ``period`` seconds, down to ``floor``."""

    c: float = 0.998
    period: float = 0.001
    floor: float = 0.6

    def __post_init__(self):
        if not 0 < self.c <= 1:
            raise ValueError(f"contraction c must be in (0, 1], got {self.c!r}")
        if not self.period > 0:
            raise ValueError(f"contraction period must be positive (s), got {self.period!r}")
        if not 0 < self.floor <= 1:
            raise ValueError(f"rest-length floor must be in (0, 1], got {self.floor!r}")

    def _active(self, a_int: float) -> float:
        return max(self.floor, self.c ** (a_int / self.period))

    def factor(self, act: Activation, t: float) -> float:
        """Total rest-length factor at time ``t`` (1 = rest, ``floor`` = fully shortened)."""
        if t <= act.release_start:
            return self._active(act.integral(t))
        f_rel = self._active(act.integral(act.release_start))
        return 1.0 - (1.0 - f_rel) * act.level(t)
