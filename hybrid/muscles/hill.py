"""Hill-type muscle: the curves and the activation dynamics (one source each).

The curves are De Groote et al. 2016 (Ann. Biomed. Eng. 44:2922) as OpenSim's
``DeGrooteFregly2016Muscle`` implements them, so that our forces and
OpenSim's agree to round-off (tested against the ``opensim`` package):

* active force-length ``f_L(l)``, ``l`` the fibre length over the optimal
  fibre length: a sum of three Gaussian-like terms, 1 at ``l = 1``;
* passive force-length ``f_PE(l) = (exp(k (l - 1) / e0) - o) / (exp(k) - o)``,
  ``k = 4``, ``e0 = 0.6`` (the strain at which the passive force is ``F0``),
  ``o`` the offset that makes it 0 at ``l = 0.2``;
* force-velocity ``f_V(v) = d1 asinh(d2 v + d3) + d4``, ``v`` the fibre
  velocity over ``v_max`` (10 optimal lengths per second by default;
  negative: shortening): 0 at ``v = -1``, 1 at ``v = 0``, ~1.8 when
  lengthening fast. ``d1``, ``d4`` follow from those two conditions.

The fibre force is ``F0 (a f_L(l) f_V(v) + f_PE(l))`` along the fibre.
Pennation is ignored (the cells' long axis is the fibre direction).

MuJoCo's muscle curves (``[materials] force_curves = "myoleg"``: the
peer's, for comparisons) are the other set, per muscle ``(lmin, lmax,
fpmax, fvmax)`` (MuJoCo's ``gainprm[4:9]`` but ``vmax``, here ``v_max``):
the active force-length curve four quadratic pieces, 0 outside ``[lmin,
lmax]``, 1 at ``l = 1``, 1/2 half way to either end (``mju_muscleGainLength``);
the passive a half quadratic from ``l = 1`` to ``b = (1 + lmax) / 2``,
``fpmax / 2`` there, linear on; force-velocity ``(v + 1)^2`` shortening
(0 from ``v = -1``), ``fvmax - (fvmax - 1 - v)^2 / (fvmax - 1)``
lengthening up to ``fvmax`` (``mju_muscleGain``, ``mju_muscleBias``;
tested against MuJoCo's own).

Activation dynamics: Thelen 2003 (after Zajac 1989), ``da/dt = (u - a) /
tau(a, u)`` with ``tau = tau_act (0.5 + 1.5 a)`` when ``u > a`` and
``tau_deact / (0.5 + 1.5 a)`` otherwise (10 ms and 40 ms by default).
:meth:`ActivationDynamics.step` advances it exactly for an excitation held
over the step: the falling branch in closed form, the rising one through
the Lambert W function, so any step size gives the same curve (no explicit
Euler error, no step limit).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.special import lambertw

from ..elastic.kernels.jit import jit

#: De Groote 2016 active force-length constants (b1i, b2i, b3i, b4i), i = 1..3,
#: with OpenSim's digits
B = np.array([[0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465],
              [0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188],
              [0.1, 1.0, 0.5 * np.sqrt(0.5), 0.0]])
#: force-velocity shape constants (d2, d3); d1 and d4 normalise the curve
D2, D3 = -8.149, -0.374
D1 = -1.0 / (np.arcsinh(-D2 + D3) - np.arcsinh(D3))
D4 = 1.0 - D1 * np.arcsinh(D3)
#: passive force-length: exponential shape, strain at F0, fibre length where it is 0
K_PE, E0, L_MIN = 4.0, 0.6, 0.2
_OFFSET = np.exp(K_PE * (L_MIN - 1.0) / E0)
_PE_SCALE = np.exp(K_PE) - _OFFSET
#: MuJoCo's mjMINVAL: the smallest denominator its muscle curves take
_MINVAL = 1e-15


def active_force_length_and_slope(l):
    """``(f_L, df_L/dl)``: the active force multiplier at normalised fibre
    length ``l`` and its slope (closed form), from one evaluation of its terms."""
    l = np.asarray(l, float)[..., None]
    den = B[:, 2] + B[:, 3] * l
    x = (l - B[:, 1]) / den
    g = B[:, 0] * np.exp(-0.5 * x * x)
    dx = (B[:, 2] + B[:, 3] * B[:, 1]) / (den * den)
    return g.sum(axis=-1), np.sum(-g * x * dx, axis=-1)


def active_force_length(l):
    """``f_L``: active force multiplier at normalised fibre length ``l``."""
    return active_force_length_and_slope(l)[0]


def active_force_length_slope(l):
    """``df_L/dl`` (closed form)."""
    return active_force_length_and_slope(l)[1]


def passive_force_length_and_slope(l):
    """``(f_PE, df_PE/dl)``: the passive force multiplier at normalised fibre
    length ``l`` (0 below 0.2) and its slope (0 there, where it is held at 0)."""
    l = np.asarray(l, float)
    e = np.exp(K_PE * (np.maximum(l, L_MIN) - 1.0) / E0) / _PE_SCALE
    return e - _OFFSET / _PE_SCALE, np.where(l > L_MIN, e * (K_PE / E0), 0.0)


def passive_force_length(l):
    """``f_PE``: passive force multiplier at normalised fibre length ``l`` (0 below 0.2)."""
    return passive_force_length_and_slope(l)[0]


def passive_force_length_slope(l):
    """``df_PE/dl`` (0 below 0.2, where ``f_PE`` is held at 0)."""
    return passive_force_length_and_slope(l)[1]


def force_velocity(v):
    """``f_V``: force multiplier at normalised fibre velocity ``v`` (shortening < 0)."""
    return D1 * np.arcsinh(D2 * np.asarray(v, float) + D3) + D4


def force_velocity_slope(v):
    """``df_V/dv`` at normalised fibre velocity ``v`` (> 0 everywhere)."""
    x = D2 * np.asarray(v, float) + D3
    return D1 * D2 / np.sqrt(x * x + 1.0)


def force_velocity_inverse(f):
    """The normalised velocity at which ``f_V`` equals ``f``."""
    return (np.sinh((np.asarray(f, float) - D4) / D1) - D3) / D2


def mujoco_curves_and_slopes(l, v, curves):
    """MuJoCo's muscle curves (module docstring) at normalised fibre length
    ``l`` and velocity ``v`` (``(n,)`` each), ``curves`` ``(n, 4)`` each
    muscle's ``(lmin, lmax, fpmax, fvmax)``: ``(f_L, df_L/dl, f_PE,
    df_PE/dl, f_V, df_V/dv)``, each ``(n,)``."""
    l, v = np.asarray(l, float), np.asarray(v, float)
    lmin, lmax, fpmax, fvmax = np.asarray(curves, float).T
    a, b = 0.5 * (lmin + 1.0), 0.5 * (1.0 + lmax)
    lo_w, mid_lo = np.maximum(a - lmin, _MINVAL), np.maximum(1.0 - a, _MINVAL)
    mid_hi, hi_w = np.maximum(b - 1.0, _MINVAL), np.maximum(lmax - b, _MINVAL)
    inside = (lmin <= l) & (l <= lmax)
    x1, x2, x3, x4 = (l - lmin) / lo_w, (1.0 - l) / mid_lo, (l - 1.0) / mid_hi, (lmax - l) / hi_w
    fl = np.select([l <= a, l <= 1.0, l <= b], [0.5 * x1 * x1, 1 - 0.5 * x2 * x2,
                                                 1 - 0.5 * x3 * x3], 0.5 * x4 * x4)
    dfl = np.select([l <= a, l <= 1.0, l <= b], [x1 / lo_w, x2 / mid_lo, -x3 / mid_hi],
                    -x4 / hi_w)
    fl, dfl = np.where(inside, fl, 0.0), np.where(inside, dfl, 0.0)
    xp, xq = (l - 1.0) / mid_hi, (l - b) / mid_hi
    fpe = np.where(l <= 1.0, 0.0, np.where(l <= b, fpmax * 0.5 * xp * xp, fpmax * (0.5 + xq)))
    dfpe = np.where(l <= 1.0, 0.0, np.where(l <= b, fpmax * xp / mid_hi, fpmax / mid_hi))
    y = fvmax - 1.0
    ys = np.maximum(y, _MINVAL)
    fv = np.select([v <= -1.0, v <= 0.0, v <= y], [0.0, (v + 1.0) ** 2, fvmax - (y - v) ** 2 / ys],
                   fvmax)
    dfv = np.select([v <= -1.0, v <= 0.0, v <= y], [0.0, 2.0 * (v + 1.0), 2.0 * (y - v) / ys],
                    0.0)
    return fl, dfl, fpe, dfpe, fv, dfv


@dataclasses.dataclass(frozen=True)
class ActivationDynamics:
    """Thelen 2003 first-order activation dynamics (see the module docstring).

    Attributes:
        tau_act, tau_deact: time constants, s.
        a_min: the floor of activation (OpenSim's minimum, keeps ``f_V`` away
            from a zero force; 0 allowed).
    """

    tau_act: float = 0.010
    tau_deact: float = 0.040
    a_min: float = 0.0

    def __post_init__(self):
        if not (self.tau_act > 0 and self.tau_deact > 0 and 0 <= self.a_min < 1):
            raise ValueError("activation time constants must be positive and a_min in [0, 1)")

    def rate(self, a, u):
        """``da/dt`` at activation ``a`` and excitation ``u`` (arrays)."""
        a, u = np.asarray(a, float), np.asarray(u, float)
        c = 0.5 + 1.5 * a
        return np.where(u > a, (u - a) / (self.tau_act * c), (u - a) * c / self.tau_deact)

    def step(self, a, u, h: float, backend: str = "numpy"):
        """Activation after ``h`` seconds from ``a`` with the excitation ``u``
        held (arrays of one shape; ``u`` is clipped to ``[a_min, 1]``). Exact.
        ``backend = "numba"``: one compiled pass (:func:`activation_step`, its
        Lambert W by Halley's iteration to round-off; the same curve to ~1e-15)."""
        if backend == "numba":
            a = np.ascontiguousarray(a, float).ravel()
            out = np.empty_like(a)
            activation_step(a, np.ascontiguousarray(u, float).ravel(), float(h),
                            self.tau_act, self.tau_deact, self.a_min, out)
            return out.reshape(np.shape(u))
        a = np.asarray(a, float)
        # (np.minimum/np.maximum and the arrays' own any: np.clip and np.any cost
        # ~10 us each on a few muscles, once a step)
        u = np.minimum(np.maximum(np.asarray(u, float), self.a_min), 1.0)
        out = u.copy()
        c = 0.5 + 1.5 * u
        up, down = u > a, u < a
        if down.any():
            # ln((0.5 + 1.5 a) / (a - u)) / c grows by h / tau_deact
            a0, u0, c0 = a[down], u[down], c[down]
            k = (0.5 + 1.5 * a0) / (a0 - u0) * np.exp(c0 * h / self.tau_deact)
            out[down] = (0.5 + k * u0) / (k - 1.5)
        if up.any():
            # with w = u - a: c ln w - 1.5 w falls by h / tau_act, so
            # w1 = -(c / 1.5) W(-(1.5 / c) exp(r / c)), r = c ln w0 - 1.5 w0 - h / tau_act
            a0, u0, c0 = a[up], u[up], c[up]
            w0 = u0 - a0
            r = c0 * np.log(w0) - 1.5 * w0 - h / self.tau_act
            z = -(1.5 / c0) * np.exp(r / c0)
            w1 = -(c0 / 1.5) * lambertw(z, 0).real
            out[up] = u0 - w1
        return out


def _lambert_w0(z):
    """The principal branch of Lambert's W at ``z`` in ``(-1/e, 0]`` (Halley's
    iteration from the branch point's series or the origin's, to round-off)."""
    if z == 0.0:
        return 0.0
    if z < -0.25:  # near the branch point -1/e
        p = np.sqrt(max(2.0 * (np.e * z + 1.0), 0.0))
        w = -1.0 + p - p * p / 3.0 + 11.0 / 72.0 * p * p * p
    else:
        w = z - z * z + 1.5 * z * z * z
    for _ in range(20):
        ew = np.exp(w)
        f = w * ew - z
        wp1 = w + 1.0
        if wp1 == 0.0:
            break
        step = f / (ew * wp1 - (w + 2.0) * f / (2.0 * wp1))
        w -= step
        if abs(step) <= 1e-16 * (1.0 + abs(w)):
            break
    return w


def _activation_step(a, u, h, tau_act, tau_deact, a_min, out):
    """:meth:`ActivationDynamics.step` compiled: the same closed forms per muscle."""
    for i in range(a.shape[0]):
        ui = min(max(u[i], a_min), 1.0)
        ai = a[i]
        c = 0.5 + 1.5 * ui
        if ui < ai:
            k = (0.5 + 1.5 * ai) / (ai - ui) * np.exp(c * h / tau_deact)
            out[i] = (0.5 + k * ui) / (k - 1.5)
        elif ui > ai:
            w0 = ui - ai
            r = c * np.log(w0) - 1.5 * w0 - h / tau_act
            z = -(1.5 / c) * np.exp(r / c)
            out[i] = ui + (c / 1.5) * _lambert_w0(z)
        else:
            out[i] = ui


def _fibre_force_kernel(f0, l_opt, l_rest, norm_rest, v_max, activation, length, rate,
                        curves, t_out, c_out, k_out, l_out, v_out):
    """The fibre force of every muscle compiled (numba; what
    :meth:`hybrid.muscles.fibres.HillParameters.tension` and ``normalised``
    compute with the curves above, scalar by scalar in one call: their numpy
    versions cost ~25 calls on a handful of muscles, every step): ``t_out``
    the force ``F0 (a f_L f_V + f_PE)`` N, ``c_out`` its slope in the length
    rate N s/m, ``k_out`` in the length N/m, ``l_out``/``v_out`` the
    normalised fibre length and velocity. ``curves``: ``(n, 4)`` MuJoCo's
    curves per muscle (:func:`mujoco_curves_and_slopes`), or ``(0, 4)``: De
    Groote's."""
    mj = curves.shape[0] > 0
    for m in range(f0.shape[0]):
        lo = l_opt[m] if l_opt[m] > 0.0 else 1.0
        l = norm_rest[m] + (length[m] - l_rest[m]) / lo
        v = rate[m] / (v_max * lo)
        af = f0[m] * activation[m]
        if mj:
            fl, dfl, fpe, dfpe, fv, dfv = _mujoco_point(l, v, curves[m, 0], curves[m, 1],
                                                        curves[m, 2], curves[m, 3])
            c_out[m] = af * fl * dfv / (v_max * lo)
        else:
            fl = 0.0
            dfl = 0.0
            for i in range(3):
                den = B[i, 2] + B[i, 3] * l
                x = (l - B[i, 1]) / den
                g = B[i, 0] * np.exp(-0.5 * x * x)
                fl += g
                dfl += -g * x * ((B[i, 2] + B[i, 3] * B[i, 1]) / (den * den))
            e = np.exp(K_PE * (max(l, L_MIN) - 1.0) / E0) / _PE_SCALE
            fpe = e - _OFFSET / _PE_SCALE
            dfpe = e * (K_PE / E0) if l > L_MIN else 0.0
            xv = D2 * v + D3
            fv = D1 * np.arcsinh(xv) + D4
            if fv <= 0.0:  # past the maximum shortening velocity: no force, no slope
                fv = 0.0
                c_out[m] = 0.0
            else:
                c_out[m] = af * fl * (D1 * D2 / np.sqrt(xv * xv + 1.0)) / (v_max * lo)
        t_out[m] = af * fl * fv + f0[m] * fpe
        k_out[m] = (af * dfl * fv + f0[m] * dfpe) / lo
        l_out[m] = l
        v_out[m] = v


def _mujoco_point(l, v, lmin, lmax, fpmax, fvmax):
    """:func:`mujoco_curves_and_slopes` for one muscle, on scalars (compiled)."""
    fl = dfl = 0.0
    a, b = 0.5 * (lmin + 1.0), 0.5 * (1.0 + lmax)
    mid_hi = max(b - 1.0, _MINVAL)
    if lmin <= l <= lmax:
        if l <= a:
            w = max(a - lmin, _MINVAL)
            x = (l - lmin) / w
            fl, dfl = 0.5 * x * x, x / w
        elif l <= 1.0:
            w = max(1.0 - a, _MINVAL)
            x = (1.0 - l) / w
            fl, dfl = 1.0 - 0.5 * x * x, x / w
        elif l <= b:
            x = (l - 1.0) / mid_hi
            fl, dfl = 1.0 - 0.5 * x * x, -x / mid_hi
        else:
            w = max(lmax - b, _MINVAL)
            x = (lmax - l) / w
            fl, dfl = 0.5 * x * x, -x / w
    fpe = dfpe = 0.0
    if l > b:
        fpe, dfpe = fpmax * (0.5 + (l - b) / mid_hi), fpmax / mid_hi
    elif l > 1.0:
        x = (l - 1.0) / mid_hi
        fpe, dfpe = fpmax * 0.5 * x * x, fpmax * x / mid_hi
    y = fvmax - 1.0
    ys = max(y, _MINVAL)
    if v <= -1.0:
        fv, dfv = 0.0, 0.0
    elif v <= 0.0:
        fv, dfv = (v + 1.0) * (v + 1.0), 2.0 * (v + 1.0)
    elif v <= y:
        fv, dfv = fvmax - (y - v) * (y - v) / ys, 2.0 * (y - v) / ys
    else:
        fv, dfv = fvmax, 0.0
    return fl, dfl, fpe, dfpe, fv, dfv


#: compiled (None without numba: :mod:`hybrid.elastic.kernels.jit`)
_mujoco_point = jit(_mujoco_point)  # a callee before its callers
fibre_force_kernel = jit(_fibre_force_kernel)
_lambert_w0 = jit(_lambert_w0)
activation_step = jit(_activation_step)
