"""Activation schedules and the contraction they drive (eq. 4 as a rate in time).

The paper shrinks a contracting muscle's rest shapes by ``c = 0.998`` per
frame of 1 ms. Applied per step that would depend on the time step, so here
contraction is a rate (PAPER_NOTES section 5): while a muscle is active its
rest length is ``L(t) = L0 * c ** (A(t) / period)``, ``A(t)`` the time integral
of the activation level, never below ``floor * L0``. On release the rest
length returns to ``L0`` in step with the falling activation:
``L = L0 * (1 - (1 - f_rel) * a(t))``, ``f_rel`` the factor at release.
Everything is closed-form in ``t``, so any time step sees the same schedule.

Per-muscle excitations (:class:`Excitations`: a scene's ``[excitations]``
curves, an OpenSim ``.sto`` or a CSV) go through first-order activation
dynamics (:class:`hybrid.muscles.hill.ActivationDynamics`, exact per step);
each muscle's activation ``a_m``, its integral ``A_m`` and its maximum so far
set its rest-length factor ``1 - (1 - f_c(A_m)) a_m / max a_m``
(``f_c(A) = max(floor, c ** (A / period))``): shortening at the schedule's
rate while the activation holds, returning to ``L0`` in step with a falling
one (:meth:`Contraction.factors`). The ``[activation]`` schedule is an
activation already (the paper's model) and skips the dynamics.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def ratio_or_zero(num, den) -> np.ndarray:
    """``num / den`` elementwise, 0 where ``den`` is not positive."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    ok = den > 0
    return np.where(ok, num / np.where(ok, den, 1.0), 0.0)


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

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times s, levels)``: the schedule as the corners of a piecewise-linear
        curve (a ramp of 0 s becomes 1 ns, so times strictly increase)."""
        tiny = 1e-9
        t = [self.start, self.start + max(self.ramp, tiny)]
        v = [0.0, 1.0]
        if math.isfinite(self.hold):
            t += [t[-1] + self.hold, t[-1] + self.hold + max(self.release, tiny)]
            v += [1.0, 0.0]
        t, v = np.array(t), np.array(v)
        keep = np.concatenate([[True], np.diff(t) > 0])  # hold = 0: one corner
        return t[keep], v[keep]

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

    def factors(self, level, integral, peak) -> np.ndarray:
        """Rest-length factors of muscles whose activation is ``level`` now, its
        time integral ``integral`` (s) and its maximum so far ``peak``
        (arrays): ``1 - (1 - f_c(A)) a / max a``."""
        fc = np.maximum(self.floor, self.c ** (np.asarray(integral) / self.period))
        return 1.0 - (1.0 - fc) * ratio_or_zero(level, peak)


#: bounds on an excitation table
MAX_ROWS = 1_000_000


class Excitations:
    """Per-muscle excitation curves in [0, 1], piecewise linear in time.

    Args:
        times: ``(K,)`` strictly increasing, s (before the first row the first
            row's values hold, after the last the last row's).
        values: ``(K, M)`` levels in [0, 1].
        names: ``(M,)`` muscle names.
        source: where they came from, for messages.
        activations: the curves are activations (an OpenSim states file's
            ``/forceset/NAME/activation``), which the muscles follow directly,
            not excitations for the activation dynamics.
    """

    def __init__(self, times, values, names, source: str = "excitations",
                 activations: bool = False):
        self.activations = bool(activations)
        t = np.asarray(times, float)
        v = np.asarray(values, float).reshape(len(t), -1)
        if not 1 <= len(t) <= MAX_ROWS:
            raise ValueError(f"{source}: needs 1 to {MAX_ROWS:,} rows, got {len(t)}")
        if not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
            raise ValueError(f"{source}: times must be finite and strictly increasing")
        bad = ~(np.isfinite(v) & (v >= 0) & (v <= 1))
        if bad.any():
            k, m = np.argwhere(bad)[0]
            raise ValueError(f"{source}: {names[m]!r} at t = {t[k]:g} s is {v[k, m]!r}; "
                             f"excitations are in [0, 1]")
        if v.shape[1] != len(names):
            raise ValueError(f"{source}: {v.shape[1]} columns for {len(names)} names")
        self.times, self.values, self.names = t, v, list(names)
        self._last = (None, None)  # (t, excitations at t): the step asks for each t twice

    @classmethod
    def from_curves(cls, curves: dict, source: str = "excitations") -> "Excitations":
        """From ``{name: ((t, u), ...)}``, each curve with its own times (merged
        onto their union: exact, the curves being piecewise linear)."""
        times = np.unique(np.concatenate([np.asarray(c, float)[:, 0] for c in curves.values()]))
        values = np.stack([np.interp(times, *np.asarray(c, float).T) for c in curves.values()],
                          axis=1)
        return cls(times, values, list(curves), source)

    def at(self, t: float) -> np.ndarray:
        """``(M,)`` excitations at time ``t`` (a new array each call)."""
        if self._last[0] == t:
            return self._last[1].copy()
        tt, v = self.times, self.values
        if t <= tt[0]:
            out = v[0].copy()
        elif t >= tt[-1]:
            out = v[-1].copy()
        else:
            k = int(np.searchsorted(tt, t, side="right")) - 1
            w = (t - tt[k]) / (tt[k + 1] - tt[k])
            out = v[k] + w * (v[k + 1] - v[k])
        self._last = (t, out.copy())
        return out
