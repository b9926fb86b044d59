"""Hill-type fibre force on the cells: the muscle's path, its length, its tension.

How the force lives in the cells (the design). Each muscle is a
chain of prism cells between slices; its *path* runs through the centroids
of their cross-sections (each cell's bottom and top polygon), from belly end
to belly end, and its length ``L`` is the fibre length (pennation ignored:
the path is the fibre direction; rigid tendon: the fibres take every change
of the belly's length). The muscle's fibre force acts as a tension ``T``
along that path: the vertex forces are ``-T dL/dx``, so

* they do work ``-T dL`` exactly (a contractile element, not a stiffness):
  no transverse or shear stiffness comes with activation, so the cells stay
  as soft as passive muscle (30 kPa) and the time step is set by them;
* the tension is the same through every cross-section and reaches the two
  end polygons whole (``+T u`` on the insertion end towards the origin, the
  opposite on the origin end); where the path bends it pushes sideways on the
  belly (its curvature), and where the belly wraps the condyles it presses on
  them;
* the cells carry the passive tissue and, with the volume constraint
  (:class:`hybrid.elastic.volume.VolumeConstraint`), a shortening muscle
  bulges at constant volume.

``T = F0 (a f_L(l) f_V(v) + f_PE(l))`` (De Groote 2016, :mod:`.hill`) with
``l = l_rest + (L - L_rest) / L_opt`` (``l_rest``: the tissue table's
``rest_fibre_length_norm``, 1 by default: the standing pose is the optimal
fibre length; ``L_rest``: the belly's length at rest taut, its rest length
less the slack a pulling belly takes up when it straightens,
:func:`hybrid.build.muscles.taut_slack`), ``v = dL/dt / (10 L_opt / s)``. F0 and ``L_opt``
come from the tissue table (Rajagopal 2016 forces and Ward 2009 fibre
lengths for the hamstrings); a muscle without them gets F0 = 61 N/cm^2 x its
mean cross-section and its belly length as ``L_opt``.

What is stiff in it is taken implicitly, per muscle
(:meth:`FibrePaths.implicit_step`): the taut path's geometric stiffness
``T (I - u u^T) / l`` (1-cm segments of 10 g ring at ~5,000 rad/s under
1 kN), the force-velocity damping ``c = dT/d(dL/dt)`` (``F0 f_V' / v_max``:
up to ~7,800 N s/m for the semimembranosus) and the force-length stiffness.
The step's forces use ``T`` at its start; after the explicit step a small
dense solve on the muscle's nodes corrects the velocities (and positions):
the trapezoidal (theta = 1/2) rule by default, stable for any tension and
damping. Backward Euler (theta = 1) is stable too, but takes the stiff
parts at the step's end: the force a full step ahead of the positions it
moves, an error of first order in the step (0.71 deg on the knee at 1 ms
against 0.25 ms); the trapezoid centres them and is second order (0.23 deg),
all three parts (geometric, f_V, f_L) contributing about alike. Two details, each from
a failure: a segment acts through ``sqrt(l^2 + eps^2)`` (``eps = 0.2`` of its
rest length), so a cell crushed to no length keeps a smooth direction and a
bounded stiffness; and a vertex that several contracting muscles' polygons
share belongs to one of them (:func:`_own_vertices`), because muscles
solved one after the other while pulling on the same vertices rang at high
tension.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from ..elastic import CellModel
from ..elastic.kernels import resolve_backend
from ..elastic.kernels.jit import jit
from .hill import (active_force_length_and_slope, fibre_force_kernel, force_velocity,
                   force_velocity_slope, mujoco_curves_and_slopes,
                   passive_force_length_and_slope)

#: maximum shortening velocity, optimal fibre lengths per second (De Groote 2016)
V_MAX = 10.0
#: the implicit fibre step's theta (:meth:`FibrePaths.implicit_step`): the trapezoid
THETA = 0.5
#: a segment's regularising length over its rest length (:class:`FibrePaths`)
SEGMENT_EPS = 0.2


class FibreLayout(NamedTuple):
    """The solved muscles' paths as :func:`implicit_kernel` takes them (module
    docstring of :func:`_implicit_kernel`)."""

    order: np.ndarray
    node_adr: np.ndarray
    nodes: np.ndarray
    seg_adr: np.ndarray
    seg_la: np.ndarray
    seg_lb: np.ndarray
    node_mass: np.ndarray
    ring_adr: np.ndarray
    ring_vert: np.ndarray
    ring_w: np.ndarray
    move_w: np.ndarray


class FibreLoads(NamedTuple):
    """A step's fibre forces per muscle: the path's rate the damping is
    relative to ``rate_ref`` m/s, the part of the rate its nodes do not make
    ``rate_ext`` m/s, its ``tension`` N and its slopes ``damping`` N s/m and
    ``stiffness`` N/m; the path's directions ``g`` per node, ``u`` and
    regularised lengths ``soft`` per solved segment."""

    g: np.ndarray
    u: np.ndarray
    soft: np.ndarray
    rate_ref: np.ndarray
    rate_ext: np.ndarray
    tension: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray


class PathGraph(NamedTuple):
    """The fibre paths' graph as :func:`geometry_kernel` takes it: the ring
    (node from vertices) and the incidence (node from segments) in CSR, each
    segment's ends and muscle, each node's muscle."""

    ring_adr: np.ndarray
    ring_vert: np.ndarray
    ring_w: np.ndarray
    inc_adr: np.ndarray
    inc_seg: np.ndarray
    inc_w: np.ndarray
    seg_a: np.ndarray
    seg_b: np.ndarray
    seg_muscle: np.ndarray
    node_muscle: np.ndarray


def _inverse3(a, out):
    """``out`` = the inverse of the 3x3 ``a`` (cofactors over the determinant)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    r = 1.0 / (a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02)
    out[0, 0] = c00 * r
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) * r
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) * r
    out[1, 0] = c01 * r
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) * r
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) * r
    out[2, 0] = c02 * r
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) * r
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) * r


def _chain_solve(diag, upper, x, k, pinv, c):
    """Solve, in place on ``x (k, 3, ncol)``, the block-tridiagonal system
    whose 3x3 diagonal blocks are ``diag[:k]`` (overwritten) and whose
    blocks above the diagonal are ``upper[:k-1]`` (``A[i, i+1]``; below it
    their transposes): block elimination down the chain, then back
    substitution (``pinv``, ``c``: scratch, ``(k, 3, 3)`` and ``(3, 3)``)."""
    ncol = x.shape[2]
    _inverse3(diag[0], pinv[0])
    for i in range(1, k):
        e = upper[i - 1]
        for p in range(3):  # c = e^T pinv[i-1]
            for q in range(3):
                c[p, q] = e[0, p] * pinv[i - 1, 0, q] + e[1, p] * pinv[i - 1, 1, q] \
                    + e[2, p] * pinv[i - 1, 2, q]
        for p in range(3):
            for q in range(3):
                diag[i, p, q] -= c[p, 0] * e[0, q] + c[p, 1] * e[1, q] + c[p, 2] * e[2, q]
            for r in range(ncol):
                x[i, p, r] -= c[p, 0] * x[i - 1, 0, r] + c[p, 1] * x[i - 1, 1, r] \
                    + c[p, 2] * x[i - 1, 2, r]
        _inverse3(diag[i], pinv[i])
    for i in range(k - 1, -1, -1):
        for r in range(ncol):
            b0, b1, b2 = x[i, 0, r], x[i, 1, r], x[i, 2, r]
            if i < k - 1:
                e = upper[i]
                for q in range(3):
                    b0 -= e[0, q] * x[i + 1, q, r]
                    b1 -= e[1, q] * x[i + 1, q, r]
                    b2 -= e[2, q] * x[i + 1, q, r]
            for p in range(3):
                x[i, p, r] = pinv[i, p, 0] * b0 + pinv[i, p, 1] * b1 + pinv[i, p, 2] * b2


def _move_ring(ring_adr, ring_vert, move_w, node, d0, d1, d2, h, vert_pos, vert_vel):
    """A node's velocity change ``(d0, d1, d2)`` onto its polygon's free
    vertices (each by its share ``move_w``; positions by ``h`` times it)."""
    for r in range(ring_adr[node], ring_adr[node + 1]):
        w = move_w[r]
        if w != 0.0:
            v = ring_vert[r]
            vert_vel[v, 0] += w * d0
            vert_vel[v, 1] += w * d1
            vert_vel[v, 2] += w * d2
            vert_pos[v, 0] += h * (w * d0)
            vert_pos[v, 1] += h * (w * d1)
            vert_pos[v, 2] += h * (w * d2)


def _is_chain(seg_la, seg_lb, s0, s1):
    """Whether a muscle's segments ``s0:s1`` each join consecutive nodes."""
    for s in range(s0, s1):
        if abs(seg_la[s] - seg_lb[s]) != 1:
            return False
    return True


_inverse3 = jit(_inverse3, inline=True)
_chain_solve = jit(_chain_solve)
_is_chain = jit(_is_chain, inline=True)
_move_ring = jit(_move_ring, inline=True)


def _chain_muscle(layout, loads, h, j, vert_pos, vert_vel, extra_f, extra_t, rate_out, anchor_k,
                  anchor_vel, sc):
    """:func:`_implicit_kernel` for solved muscle ``j`` whose path is a chain
    (each segment joins consecutive nodes): the same system, its geometric
    stiffness block-tridiagonal and the damping and force-length terms one
    rank-one term ``rank1 g g^T``, solved by :func:`_chain_solve` for the
    right-hand side and for ``g`` together and combined by Sherman and
    Morrison's formula (~k 3x3 products where the dense solve took ~(3k)^3;
    the same solution to round-off). ``sc``: work arrays, the geometric
    stiffness' diagonal and upper blocks ``(kmax, 3, 3)``, the system's, the
    right-hand side with ``g`` beside it ``(kmax, 3, 2)``, the solver's
    scratch ``(kmax, 3, 3)`` and ``(3, 3)``, the nodes' ``g``, velocities and
    anchor loads ``(kmax, 3)``."""
    (order, node_adr, nodes, seg_adr, seg_la, seg_lb, node_mass, ring_adr, ring_vert, ring_w,
     move_w) = layout
    g, u, soft, rate_ref, rate_ext, tension, damping, stiffness = loads
    m = order[j]
    n0, n1 = node_adr[j], node_adr[j + 1]
    k = n1 - n0
    t = tension[m]
    dkg, ekg, dsys, esys, x, pinv, cs, gv, vp, kav = sc
    dkg[:k] = 0.0
    ekg[:k] = 0.0
    for s in range(seg_adr[j], seg_adr[j + 1]):
        a, b = seg_la[s], seg_lb[s]
        lo = min(a, b)
        c_l = t / soft[s]
        for p in range(3):
            for q in range(3):
                e = c_l * ((1.0 if p == q else 0.0) - u[s, p] * u[s, q])
                dkg[a, p, q] += e
                dkg[b, p, q] += e
                ekg[lo, p, q] -= e
    for i in range(k):
        nn = nodes[n0 + i]
        for p in range(3):
            kav[i, p] = 0.0
            gv[i, p] = g[nn, p]
            vp[i, p] = 0.0
        if node_mass[nn] > 0.0:
            for p in range(3):
                for q in range(3):
                    e = t * anchor_k[nn, p, q]
                    dkg[i, p, q] += e
                    kav[i, p] += e * anchor_vel[nn, q]
        for r in range(ring_adr[nn], ring_adr[nn + 1]):
            v = ring_vert[r]
            for p in range(3):
                vp[i, p] += ring_w[r] * vert_vel[v, p]
    c = damping[m]
    kl = max(stiffness[m], 0.0)
    rank1 = h * h * kl + h * c
    gvp = 0.0
    for i in range(k):
        gvp += gv[i, 0] * vp[i, 0] + gv[i, 1] * vp[i, 1] + gv[i, 2] * vp[i, 2]
    base = h * c * rate_ref[m] - rank1 * rate_ext[m] - rank1 * gvp
    finite = True
    for i in range(k):
        held = node_mass[nodes[n0 + i]] <= 0.0
        # the coupling to the next node, none where either is held
        coupled = i + 1 < k and not held and node_mass[nodes[n0 + i + 1]] > 0.0
        for p in range(3):
            kv = dkg[i, p, 0] * vp[i, 0] + dkg[i, p, 1] * vp[i, 1] + dkg[i, p, 2] * vp[i, 2]
            if i + 1 < k:
                kv += ekg[i, p, 0] * vp[i + 1, 0] + ekg[i, p, 1] * vp[i + 1, 1] \
                    + ekg[i, p, 2] * vp[i + 1, 2]
            if i > 0:
                kv += ekg[i - 1, 0, p] * vp[i - 1, 0] + ekg[i - 1, 1, p] * vp[i - 1, 1] \
                    + ekg[i - 1, 2, p] * vp[i - 1, 2]
            x[i, p, 0] = 0.0 if held else base * gv[i, p] + h * h * (kav[i, p] - kv)
            x[i, p, 1] = 0.0 if held else gv[i, p]
            for q in range(3):
                dsys[i, p, q] = (1.0 if p == q else 0.0) if held else h * h * dkg[i, p, q] + (
                    node_mass[nodes[n0 + i]] if p == q else 0.0)
                esys[i, p, q] = h * h * ekg[i, p, q] if coupled else 0.0
                if not np.isfinite(dsys[i, p, q]) or not np.isfinite(esys[i, p, q]):
                    finite = False
            if not np.isfinite(x[i, p, 0]):
                finite = False
    if not finite:
        return  # blown up: the step's divergence check names it
    _chain_solve(dsys, esys, x, k, pinv, cs)
    uy = 0.0
    uz = 0.0
    for i in range(k):
        for p in range(3):
            w = 0.0 if node_mass[nodes[n0 + i]] <= 0.0 else gv[i, p]
            uy += w * x[i, p, 0]
            uz += w * x[i, p, 1]
    coef = rank1 * uy / (1.0 + rank1 * uz)
    for i in range(k):  # d = y - coef z, kept in column 0
        for p in range(3):
            x[i, p, 0] -= coef * x[i, p, 1]
    rate_out[m] = rate_ext[m]  # the rate g . v1 + e, then the tension it adds
    for i in range(k):
        for p in range(3):
            rate_out[m] += gv[i, p] * (vp[i, p] + x[i, p, 0])
    extra_t[m] = h * kl * rate_out[m] + c * (rate_out[m] - rate_ref[m])
    dt = extra_t[m]
    for i, nn in enumerate(nodes[n0:n1]):  # the nodes' forces and velocities
        for p in range(3):
            f = 0.0
            for q in range(3):
                f += dkg[i, p, q] * (vp[i, q] + x[i, q, 0])
                if i + 1 < k:
                    f += ekg[i, p, q] * (vp[i + 1, q] + x[i + 1, q, 0])
                if i > 0:
                    f += ekg[i - 1, q, p] * (vp[i - 1, q] + x[i - 1, q, 0])
            extra_f[nn, p] = -(h * (f - kav[i, p]) + dt * gv[i, p])
        _move_ring(ring_adr, ring_vert, move_w, nn, x[i, 0, 0], x[i, 1, 0], x[i, 2, 0], h,
                   vert_pos, vert_vel)


_chain_muscle = jit(_chain_muscle)


def _implicit_kernel(layout, loads, h, vert_pos, vert_vel, extra_f, extra_t, rate_out, anchor_k,
                     anchor_vel):
    """:meth:`FibrePaths.implicit_step` compiled (``layout``: a
    :class:`FibreLayout`, ``loads``: a :class:`FibreLoads`): the same equations, muscle by
    muscle in ``order``; CSR layouts: a muscle's nodes ``nodes[node_adr[j]:
    node_adr[j+1]]``, its segments' local node numbers ``seg_la/lb[seg_adr[j]:
    ...]`` (with ``u``/``soft`` rows in the same layout), a node's vertices
    ``ring_vert[ring_adr[n]:ring_adr[n+1]]`` with weights ``ring_w`` (``move_w``:
    the velocity share of each, 0 on kinematic vertices)."""
    (order, node_adr, nodes, seg_adr, seg_la, seg_lb, node_mass, ring_adr, ring_vert, ring_w,
     move_w) = layout
    g, u, soft, rate_ref, rate_ext, tension, damping, stiffness = loads
    kmax = 1
    for j in range(order.shape[0]):
        kmax = max(kmax, node_adr[j + 1] - node_adr[j])
    # _chain_muscle's work arrays, made once a call
    chain = (np.zeros((kmax, 3, 3)), np.zeros((kmax, 3, 3)), np.zeros((kmax, 3, 3)),
             np.zeros((kmax, 3, 3)), np.zeros((kmax, 3, 2)), np.zeros((kmax, 3, 3)),
             np.zeros((3, 3)), np.zeros((kmax, 3)), np.zeros((kmax, 3)), np.zeros((kmax, 3)))
    for j in range(order.shape[0]):
        m = order[j]
        n0, n1 = node_adr[j], node_adr[j + 1]
        k = n1 - n0
        nd = 3 * k
        if _is_chain(seg_la, seg_lb, seg_adr[j], seg_adr[j + 1]):
            _chain_muscle(layout, loads, h, j, vert_pos, vert_vel, extra_f, extra_t, rate_out,
                          anchor_k, anchor_vel, chain)
            continue
        kg = np.zeros((nd, nd))
        t = tension[m]
        for s in range(seg_adr[j], seg_adr[j + 1]):
            a, b = seg_la[s], seg_lb[s]
            c_l = t / soft[s]
            for p in range(3):
                for q in range(3):
                    e = c_l * ((1.0 if p == q else 0.0) - u[s, p] * u[s, q])
                    kg[3 * a + p, 3 * a + q] += e
                    kg[3 * b + p, 3 * b + q] += e
                    kg[3 * a + p, 3 * b + q] -= e
                    kg[3 * b + p, 3 * a + q] -= e
        # free nodes held sideways by a tendon to a point (its own velocity)
        ka_v = np.zeros(nd)  # t K_a v_anchor per node
        for i in range(k):
            nn = nodes[n0 + i]
            if node_mass[nn] <= 0.0:
                continue
            for p in range(3):
                for q in range(3):
                    e = t * anchor_k[nn, p, q]
                    kg[3 * i + p, 3 * i + q] += e
                    ka_v[3 * i + p] += e * anchor_vel[nn, q]
        gv = np.empty(nd)
        vp = np.zeros(nd)
        g_v0 = rate_ref[m]
        ext = rate_ext[m]
        for i in range(k):
            nn = nodes[n0 + i]
            for p in range(3):
                gv[3 * i + p] = g[nn, p]
            for r in range(ring_adr[nn], ring_adr[nn + 1]):
                v = ring_vert[r]
                for p in range(3):
                    vp[3 * i + p] += ring_w[r] * vert_vel[v, p]
        c = damping[m]
        kl = max(stiffness[m], 0.0)
        rank1 = h * h * kl + h * c
        a_mat = np.empty((nd, nd))
        rhs = np.empty(nd)
        for p in range(nd):
            acc = (h * c * g_v0 - rank1 * ext) * gv[p] + h * h * ka_v[p]
            for q in range(nd):
                e = h * h * kg[p, q] + rank1 * gv[p] * gv[q]
                a_mat[p, q] = e
                acc -= e * vp[q]
            rhs[p] = acc
        for i in range(k):
            if node_mass[nodes[n0 + i]] <= 0.0:  # held by bones
                for p in range(3):
                    r = 3 * i + p
                    for q in range(nd):
                        a_mat[r, q] = 0.0
                        a_mat[q, r] = 0.0
                    a_mat[r, r] = 1.0
                    rhs[r] = 0.0
            else:
                for p in range(3):
                    a_mat[3 * i + p, 3 * i + p] += node_mass[nodes[n0 + i]]
        if not (np.isfinite(a_mat).all() and np.isfinite(rhs).all()):
            continue  # blown up: the step's divergence check names it
        d = np.linalg.solve(a_mat, rhs)
        g_v1 = ext
        for p in range(nd):
            g_v1 += gv[p] * (vp[p] + d[p])
        dt = h * kl * g_v1 + c * (g_v1 - g_v0)
        extra_t[m] = dt
        rate_out[m] = g_v1
        for i in range(k):
            nn = nodes[n0 + i]
            for p in range(3):
                f = 0.0
                for q in range(nd):
                    f += kg[3 * i + p, q] * (vp[q] + d[q])
                extra_f[nn, p] = -(h * (f - ka_v[3 * i + p]) + dt * gv[3 * i + p])
            _move_ring(ring_adr, ring_vert, move_w, nn, d[3 * i], d[3 * i + 1], d[3 * i + 2], h,
                       vert_pos, vert_vel)


def _geometry_kernel(graph, seg_eps, vert_pos, vert_vel, with_vel, node_pos, node_vel, u, soft,
                     g, length, rate):
    """:meth:`FibrePaths.geometry` over ``graph`` (a :class:`PathGraph`;
    ``seg_eps`` the regularisation) and
    :meth:`FibrePaths.gradient` (``seg_eps`` zeros) compiled, its sparse
    products walking the same CSR rows in the same order (the numpy version's
    ``einsum`` may pair a row's three products otherwise: the same numbers to
    round-off, tested to 1e-12): node positions (and,
    ``with_vel``, velocities) from the ring's CSR rows, the segments'
    directions ``u`` over ``soft`` (their regularised lengths; unregularised:
    their lengths, 1 where 0), ``g`` from the incidence's CSR rows, and per
    muscle (zeroed here) the path's ``length`` and, ``with_vel``, its ``rate``
    (``node_pos``/``node_vel`` come in zeroed)."""
    (ring_adr, ring_vert, ring_w, inc_adr, inc_seg, inc_w, seg_a, seg_b, seg_muscle,
     node_muscle) = graph
    nnode = ring_adr.shape[0] - 1
    for n in range(nnode):
        for e in range(ring_adr[n], ring_adr[n + 1]):
            v, w = ring_vert[e], ring_w[e]
            for p in range(3):
                node_pos[n, p] += w * vert_pos[v, p]
                if with_vel:
                    node_vel[n, p] += w * vert_vel[v, p]
    length[:] = 0.0
    rate[:] = 0.0
    for s in range(seg_a.shape[0]):
        a, b = seg_a[s], seg_b[s]
        d0 = node_pos[b, 0] - node_pos[a, 0]
        d1 = node_pos[b, 1] - node_pos[a, 1]
        d2 = node_pos[b, 2] - node_pos[a, 2]
        sq = d0 * d0 + d1 * d1 + d2 * d2
        ln = np.sqrt(sq)
        e = seg_eps[s]
        if e > 0.0:
            den = np.sqrt(sq + e * e)
        else:
            den = ln if ln > 0.0 else 1.0
        soft[s] = den
        u[s, 0] = d0 / den
        u[s, 1] = d1 / den
        u[s, 2] = d2 / den
        length[seg_muscle[s]] += ln
    for n in range(nnode):
        for p in range(3):
            acc = 0.0
            for e in range(inc_adr[n], inc_adr[n + 1]):
                acc += inc_w[e] * u[inc_seg[e], p]
            g[n, p] = acc
        if with_vel:
            rate[node_muscle[n]] += g[n, 0] * node_vel[n, 0] + g[n, 1] * node_vel[n, 1] \
                + g[n, 2] * node_vel[n, 2]


def _spread_kernel(ring_adr, ring_vert, ring_w, node_force, out):
    """:meth:`FibrePaths.vertex_forces` compiled: ``out`` (zeroed) gets each
    node's force times its ring weight on each of its vertices, node by node
    (the order of the numpy version's transposed product: the same numbers)."""
    for n in range(ring_adr.shape[0] - 1):
        for e in range(ring_adr[n], ring_adr[n + 1]):
            v, w = ring_vert[e], ring_w[e]
            for p in range(3):
                out[v, p] += w * node_force[n, p]


# compiled (None without numba: hybrid.elastic.kernels.jit)
implicit_kernel = jit(_implicit_kernel)
geometry_kernel = jit(_geometry_kernel)
spread_kernel = jit(_spread_kernel)


def _own_vertices(node_verts, node_muscle, solved):
    """Node polygons without the vertices another solved muscle's polygons
    hold too (a merged vertex goes to the lowest-numbered muscle), so that no
    vertex takes two muscles' fibre forces: their implicit steps are then
    independent (two muscles pulling on shared vertices, solved one by one,
    ring at high tension). A polygon that would lose every vertex keeps its
    own."""
    owner = {}
    for verts, m in zip(node_verts, node_muscle):
        if m in solved:
            for v in verts.tolist():
                owner[v] = min(owner.get(v, m), m)
    out = []
    for verts, m in zip(node_verts, node_muscle):
        mine = np.array([v for v in verts.tolist() if owner.get(v, m) == m], np.int64) \
            if m in solved else verts
        out.append(mine if len(mine) else verts)
    return out


class FibrePaths:
    """Every muscle's path through its cells' cross-section centroids.

    The path's *nodes* are the cross-sections (polygons) of the muscle's cells
    (a polygon two cells share is one node); each cell is a *segment* from its
    bottom node to its top node. Node positions are the polygons' centroids
    (``ring @ vert_pos``), over the vertices the polygon owns
    (:func:`_own_vertices`: for a solved muscle, not those another solved
    muscle's polygons hold too); lengths, rates and moment arms all use this
    one path.

    Args:
        model: the cell model (cells of a muscle are prisms: their first half
            of vertices the bottom polygon, the second the top).
        cell_muscle: ``(ncell,)`` muscle of every cell, -1 for none.
        nmuscle: number of muscles.
        solved: the muscles whose fibre force :meth:`implicit_step` treats
            (those with a Hill-type force).
        backend: ``numba`` (the path's geometry, the spread of node forces
            onto vertices and the implicit step compiled: the numpy
            version's sums in its order, the same numbers to round-off;
            ``auto`` where numba is installed) or ``numpy``.
    """

    def __init__(self, model: CellModel, cell_muscle: np.ndarray, nmuscle: int, solved=(),
                 backend: str = "auto"):
        self.nmuscle = nmuscle
        self.backend = resolve_backend(backend)
        node_of, node_verts, node_muscle, seg = {}, [], [], []
        for c in np.flatnonzero(cell_muscle >= 0):  # build time only
            v = model.cell_vertices(c)
            n = len(v) // 2
            ends = []
            for verts in (v[:n], v[n:2 * n]):
                key = (int(cell_muscle[c]), frozenset(verts.tolist()))
                if key not in node_of:
                    node_of[key] = len(node_verts)
                    node_verts.append(np.asarray(verts))
                    node_muscle.append(cell_muscle[c])
                ends.append(node_of[key])
            seg.append(ends)
        nnode = len(node_verts)
        node_verts = _own_vertices(node_verts, np.asarray(node_muscle), set(np.asarray(solved).tolist()))
        rows = np.repeat(np.arange(nnode), [len(v) for v in node_verts])
        cols = np.concatenate(node_verts) if nnode else np.zeros(0, np.int64)
        vals = np.repeat([1.0 / len(v) for v in node_verts], [len(v) for v in node_verts])
        #: ``(nnode, nvert)``: node positions (polygon centroids) from vertices
        self.ring = sp.csr_matrix((vals, (rows, cols)), shape=(nnode, model.nvert))
        self._spread = self.ring.T.tocsr()  # node forces -> vertex forces
        self.node_muscle = np.asarray(node_muscle, np.int64)
        free = ~model.vert_kinematic[cols]
        # a node (centroid) takes an impulse J as J / n on each free vertex: its
        # velocity changes by J sum_free 1 / (n^2 m_v), so its mass is the inverse
        # of that sum (n m for a polygon of n free vertices of mass m; 0: riding
        # on a bone)
        inv_m = model.vert_inv_mass[cols]  # 0 on bone-riding vertices
        inv = np.bincount(rows, vals**2 * inv_m, nnode)
        #: effective mass of each node, kg (0: held by bones)
        self.node_mass = np.where(inv > 0, 1.0 / np.where(inv > 0, inv, 1.0), 0.0)
        # each ring entry's share of its node's velocity change (0 on riding vertices)
        move_w = self.node_mass[rows] * vals * inv_m
        #: ``(nvert, nnode)``: a node's velocity change to its free vertices
        self._move = sp.csr_matrix((move_w[free], (cols[free], rows[free])),
                                   shape=(model.nvert, nnode))
        seg = np.asarray(seg, np.int64).reshape(-1, 2)
        self.seg_a, self.seg_b = seg[:, 0], seg[:, 1]
        self.seg_muscle = self.node_muscle[self.seg_a] if len(seg) else np.zeros(0, np.int64)
        nseg = len(self.seg_a)
        #: ``(nnode, nseg)``: +1 at each segment's top node, -1 at its bottom
        self._incidence = sp.csr_matrix(
            (np.concatenate([np.ones(nseg), -np.ones(nseg)]),
             (np.concatenate([self.seg_b, self.seg_a]), np.tile(np.arange(nseg), 2))),
            shape=(nnode, nseg))
        self._graph = None  # the compiled geometry's static arrays (_geometry_numba)
        rest = self.ring @ model.vert_rest
        #: each segment's regularising length, m: the force acts through
        #: ``sqrt(l^2 + eps^2)``, so a cell crushed to no length keeps a smooth
        #: direction and a bounded stiffness ``T / eps``
        self.seg_eps = SEGMENT_EPS * np.linalg.norm(rest[self.seg_b] - rest[self.seg_a], axis=1)
        self._no_eps = np.zeros(nseg)  # the unregularised path (moment arms, lengths)
        self._no_anchor = None  # implicit_step's zero anchors
        self._batch(np.asarray(solved, np.int64), rows, cols, move_w)

    def _batch(self, solved, rows, cols, move_w):
        """Per solved muscle: its nodes, its segments in local node numbers, and
        which nodes are held (bone-riding)."""
        self.solved = solved
        self._muscle = []
        for m in solved:  # build time only
            nodes = np.flatnonzero(self.node_muscle == m)
            local = np.full(len(self.node_muscle), -1)
            local[nodes] = np.arange(len(nodes))
            segs = np.flatnonzero(self.seg_muscle == m)
            mass = self.node_mass[nodes]
            self._muscle.append(dict(nodes=nodes, segs=segs, la=local[self.seg_a[segs]],
                                     lb=local[self.seg_b[segs]], held=np.repeat(mass <= 0, 3),
                                     ring=self.ring[nodes], move=self._move[:, nodes].tocsr(),
                                     mass=np.repeat(np.where(mass > 0, mass, 1.0), 3)))
        mus = self._muscle
        # the kernel walks the ring matrix's CSR entries: each entry's move weight
        ring = self.ring.tocsr()
        entry = sp.csr_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)),
                              shape=ring.shape)  # same pattern: the source order of each entry
        move_w = move_w[entry.data.astype(np.int64) - 1]
        cat = (lambda key, dtype: np.concatenate([x[key] for x in mus]).astype(dtype)
               if mus else np.zeros(0, dtype))
        self._kernel = dict(
            order=np.asarray(solved, np.int64),
            node_adr=np.concatenate([[0], np.cumsum([len(x["nodes"]) for x in mus])]).astype(np.int64),
            nodes=cat("nodes", np.int64),
            seg_adr=np.concatenate([[0], np.cumsum([len(x["segs"]) for x in mus])]).astype(np.int64),
            segs=cat("segs", np.int64), seg_la=cat("la", np.int64), seg_lb=cat("lb", np.int64),
            ring_adr=ring.indptr.astype(np.int64), ring_vert=ring.indices.astype(np.int64),
            ring_w=ring.data.astype(float), move_w=move_w)
        kk = self._kernel
        kk["layout"] = tuple(FibreLayout(kk["order"], kk["node_adr"], kk["nodes"], kk["seg_adr"],
                                   kk["seg_la"], kk["seg_lb"], self.node_mass, kk["ring_adr"],
                                   kk["ring_vert"], kk["ring_w"], kk["move_w"]))

    def _segments(self, vert_pos):
        """``(node positions (nnode, 3), segment vectors (nseg, 3))``."""
        p = self.ring @ vert_pos
        return p, p[self.seg_b] - p[self.seg_a]

    def geometry(self, vert_pos: np.ndarray, vert_vel: np.ndarray):
        """``(L (nmuscle,) m, rate (nmuscle,) m/s, path)``: the path lengths, the
        rates of their regularised lengths ``sum sqrt(l^2 + eps^2)`` (the force's
        potential, whose gradient per node is ``g``), and the path's state for
        the force (``g``, segment directions and regularised lengths, node
        positions and velocities)."""
        if self.backend == "numba":
            return self._geometry_numba(vert_pos, vert_vel, self.seg_eps)
        pos, seg = self._segments(vert_pos)
        vel = self.ring @ vert_vel
        sq = np.einsum("ij,ij->i", seg, seg)
        length = np.sqrt(sq)
        soft = np.sqrt(sq + self.seg_eps**2)  # the force's regularised length
        u = seg / soft[:, None]  # |u| < 1
        g = self._incidence @ u
        rate = np.bincount(self.node_muscle, np.einsum("ij,ij->i", g, vel), self.nmuscle)
        path = dict(g=g, u=u, length=soft, pos=pos, vel=vel)
        return np.bincount(self.seg_muscle, length, self.nmuscle), rate, path

    def _geometry_numba(self, vert_pos, vert_vel, eps):
        """:meth:`geometry` by :func:`geometry_kernel` (the same numbers; ``eps``
        zeros: the unregularised directions of :meth:`gradient`, no rates)."""
        ring, inc = self.ring, self._incidence
        nnode, nseg = ring.shape[0], len(self.seg_a)
        with_vel = vert_vel is not None
        pos, vel = np.zeros((nnode, 3)), np.zeros((nnode, 3))
        u, soft, g = np.empty((nseg, 3)), np.empty(nseg), np.empty((nnode, 3))
        length, rate = np.empty(self.nmuscle), np.empty(self.nmuscle)
        if self._graph is None:  # the paths' static arrays, made once
            self._graph = tuple(PathGraph(
                ring.indptr, ring.indices, ring.data, inc.indptr, inc.indices, inc.data,
                self.seg_a, self.seg_b, self.seg_muscle, self.node_muscle))
        graph = self._graph
        geometry_kernel(graph, eps, np.ascontiguousarray(vert_pos, float),
                        np.ascontiguousarray(vert_vel if with_vel else vert_pos, float),
                        with_vel, pos, vel, u, soft, g, length, rate)
        return length, rate, dict(g=g, u=u, length=soft, pos=pos, vel=vel)

    def lengths_and_gradient(self, vert_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(lengths (nmuscle,) m, dL/dP (nnode, 3))`` in one pass: the path
        lengths and the exact gradient per node (unit segment directions, no
        regularisation: for moment arms)."""
        if self.backend == "numba":
            length, _, path = self._geometry_numba(vert_pos, None, self._no_eps)
            return length, path["g"]
        _, seg = self._segments(vert_pos)
        length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
        u = seg / np.where(length > 0, length, 1.0)[:, None]
        return np.bincount(self.seg_muscle, length, self.nmuscle), self._incidence @ u

    def gradient(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(nnode, 3)`` the exact ``dL/dP`` per node (:meth:`lengths_and_gradient`)."""
        return self.lengths_and_gradient(vert_pos)[1]

    def segment_lengths(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(nseg,)`` each segment's length, m (for reports; numpy)."""
        _, d = self._segments(vert_pos)
        return np.sqrt(np.einsum("ij,ij->i", d, d))

    def lengths(self, vert_pos: np.ndarray) -> np.ndarray:
        """``(nmuscle,)`` path lengths, m."""
        if self.backend == "numba":
            return self._geometry_numba(vert_pos, None, self._no_eps)[0]
        _, d = self._segments(vert_pos)
        return np.bincount(self.seg_muscle, np.sqrt(np.einsum("ij,ij->i", d, d)), self.nmuscle)

    def node_forces(self, tension: np.ndarray, path) -> np.ndarray:
        """``(nnode, 3)`` forces ``-T dL/dP`` of the tensions ``(nmuscle,)`` N."""
        return -tension[self.node_muscle][:, None] * path["g"]

    def vertex_forces(self, node_force: np.ndarray) -> np.ndarray:
        """``(nvert, 3)``: each node's force shared by its polygon's vertices."""
        if self.backend == "numba":
            kk = self._kernel
            out = np.zeros((self.ring.shape[1], 3))
            spread_kernel(kk["ring_adr"], kk["ring_vert"], kk["ring_w"],
                          np.ascontiguousarray(node_force, float), out)
            return out
        return self._spread @ node_force

    def implicit_step(self, path, tension, damping, stiffness, h, vert_pos, vert_vel,
                      rate_ref=None, theta: float = THETA, anchor=None, rate_ext=None):
        """The fibre force's stiff parts implicitly (the theta rule: 1/2 the
        trapezoid, 1 backward Euler), after a step that applied ``-T g``
        explicitly; in place on ``vert_pos``/``vert_vel``.

        Per solved muscle, on its nodes (of effective mass ``M``, each moving
        its polygon's free vertices): the path's geometric stiffness ``K = T
        sum_seg (I - u u^T) / l`` (a taut path resists bending: 1-cm segments
        of 10 g ring at ~5,000 rad/s under 1 kN), the force-velocity damping
        ``c g g^T`` (N s/m, ``damping``) and the force-length stiffness ``k g
        g^T`` (N/m, ``stiffness``, >= 0):
        ``(M + theta (h c g g^T + h^2 (K + k g g^T))) v1 = M v' + theta h c g r0
        - theta (h c + h^2 k) g e`` (``e = rate_ext``, below)
        (what follows writes ``K``, ``c``, ``k`` for theta times them), ``v'`` the
        nodes' velocities after the explicit step, ``r0 = rate_ref`` the length
        rate the damping is relative to (``(nmuscle,)``; default the rate at
        the step's start; the simulators pass the rate ``g . v1 + e`` the last
        step left, see :meth:`hybrid.muscles.MuscleSet.fibre_implicit`), bone-riding nodes
        held. One small solve per muscle, in turn (compiled: block-tridiagonal
        elimination and a rank-one correction where the path is a chain, as
        every shipped one is, :func:`_chain_muscle`; else dense; a loop over the few
        active muscles, not over cells); the muscles' polygons share no vertex
        (:func:`_own_vertices`), so the solves are independent but for the
        cells between them. Each node's ``v1 - v'`` goes to its free vertices
        (positions ``h`` times it). ``anchor``: ``(k (nnode, 3, 3) 1/m, v
        (nnode, 3) m/s)``, free nodes held sideways by a straight tendon segment
        to a point (:meth:`hybrid.muscles.tendons.Tendons.first_segments`: ``(I
        - u u^T) / length``, times the muscle's tension) that moves at ``v``:
        that stiffness on the node's velocity relative to ``v`` joins ``K``
        (a junction on a short tendon under 1 kN rings at ~1,500 rad/s).
        ``rate_ext``: ``(nmuscle,)`` m/s, ``e``, a rate added to the nodes'
        ``g . v`` (zero by default), held over the step: the rates above are
        ``g . v + e``. The simulators pass the rate the skeleton's root's
        rigid motion would take from the nodes (``-g . w(x)``, where the root
        moves), so that the rates are measured in the root's frame: a leg
        carried rigidly keeps its tension and shape (without it, a leg carried
        at 1.3 m/s was strained by ~5e-5 m a step).
        Returns ``(extra node forces (nnode, 3) N,
        extra tension (nmuscle,) N, the rates g . v1 + e (nmuscle,) m/s)``: what the
        implicit terms add to ``-T g``, and the reference for the next step."""
        if not 0.5 <= theta <= 1.0:
            raise ValueError(f"theta = {theta} is not in [0.5, 1] (0.5: the trapezoid, "
                             "1: backward Euler)")
        tension, damping, stiffness = (theta * np.asarray(x, float)
                                       for x in (tension, damping, stiffness))
        extra_t = np.zeros(self.nmuscle)
        extra_f = np.zeros_like(path["g"])
        rate1 = np.zeros(self.nmuscle)
        rate_ext = (np.zeros(self.nmuscle) if rate_ext is None
                    else np.ascontiguousarray(rate_ext, float))
        if rate_ref is None:
            rate_ref = rate_ext + np.bincount(
                self.node_muscle, np.einsum("ij,ij->i", path["g"], path["vel"]), self.nmuscle)
        if anchor is None:  # no node anchored: zeros, made once
            nnode = len(path["g"])
            if self._no_anchor is None or len(self._no_anchor[0]) != nnode:
                self._no_anchor = (np.zeros((nnode, 3, 3)), np.zeros((nnode, 3)))
            anchor = self._no_anchor
        anchor_k, anchor_vel = (np.ascontiguousarray(a, float) for a in anchor)
        if self.backend != "numba" and not (np.isfinite(path["g"]).all()
                                            and np.isfinite(tension).all()
                                            and np.isfinite(vert_vel).all()):
            # blown up: the step's divergence check names it (the compiled
            # kernel checks each muscle's system and skips one that is not finite)
            return extra_f, extra_t, rate1
        if self.backend == "numba":
            kk = self._kernel
            loads = tuple(FibreLoads(path["g"], np.ascontiguousarray(path["u"][kk["segs"]]),
                               np.ascontiguousarray(path["length"][kk["segs"]]),
                               np.asarray(rate_ref, float), rate_ext, np.asarray(tension, float),
                               np.asarray(damping, float), np.asarray(stiffness, float)))
            implicit_kernel(kk["layout"], loads, float(h), vert_pos, vert_vel, extra_f, extra_t,
                            rate1, anchor_k, anchor_vel)
            return extra_f, extra_t, rate1
        with np.errstate(over="ignore", invalid="ignore"):  # a blow-up is skipped below
            self._implicit_numpy(path, tension, damping, stiffness, h, vert_pos, vert_vel,
                                 rate_ref, rate_ext, extra_f, extra_t, rate1, anchor_k,
                                 anchor_vel)
        return extra_f, extra_t, rate1

    def _implicit_numpy(self, path, tension, damping, stiffness, h, vert_pos, vert_vel,
                        rate_ref, rate_ext, extra_f, extra_t, rate1, anchor_k, anchor_vel):
        """:meth:`implicit_step`'s numpy reference, into ``extra_f``, ``extra_t``, ``rate1``."""
        for m, ix in zip(self.solved, self._muscle):
            nodes, segs = ix["nodes"], ix["segs"]
            k = len(nodes)
            u = path["u"][segs]
            with np.errstate(invalid="ignore", divide="ignore"):
                t_over_l = tension[m] / path["length"][segs]
            blk = t_over_l[:, None, None] * (np.eye(3) - u[:, :, None] * u[:, None, :])
            kg = np.zeros((k, k, 3, 3))
            np.add.at(kg, (ix["la"], ix["la"]), blk)
            np.add.at(kg, (ix["lb"], ix["lb"]), blk)
            np.subtract.at(kg, (ix["la"], ix["lb"]), blk)
            np.subtract.at(kg, (ix["lb"], ix["la"]), blk)
            ka = tension[m] * np.where((self.node_mass[nodes] > 0)[:, None, None],
                                       anchor_k[nodes], 0.0)
            kg[np.arange(k), np.arange(k)] += ka
            ka_v = np.einsum("kpq,kq->kp", ka, anchor_vel[nodes]).ravel()
            kg = kg.transpose(0, 2, 1, 3).reshape(3 * k, 3 * k)
            g = path["g"][nodes].ravel()
            c, kl = damping[m], max(stiffness[m], 0.0)
            stiff = (h * h) * kg + (h * h * kl + h * c) * np.outer(g, g)
            vp = (ix["ring"] @ vert_vel).ravel()
            g_v0 = rate_ref[m]
            # the correction d = v1 - v': (M + stiff) d = -stiff v' + h c g (g . v0)
            ext = rate_ext[m]
            rhs = (h * c * g_v0 - (h * h * kl + h * c) * ext) * g - stiff @ vp + (h * h) * ka_v
            held = ix["held"]
            a = np.where(held[:, None] | held[None, :], 0.0, stiff)
            a[np.diag_indices(3 * k)] += ix["mass"]
            rhs = np.where(held, 0.0, rhs)
            if not (np.isfinite(a).all() and np.isfinite(rhs).all()):
                continue  # blown up: the step's divergence check names it
            d = np.linalg.solve(a, rhs)
            v1 = vp + d
            g_v1 = g @ v1 + ext
            dt = h * kl * g_v1 + c * (g_v1 - g_v0)
            extra_t[m] = dt
            rate1[m] = g_v1
            extra_f[nodes] = -(h * (kg @ v1 - ka_v) + dt * g).reshape(k, 3)
            dv = ix["move"] @ d.reshape(k, 3)
            vert_vel += dv
            vert_pos += h * dv


@dataclasses.dataclass(frozen=True)
class HillParameters:
    """Per muscle (``(nmuscle,)`` arrays; muscles with ``f0 = 0`` produce none):
    ``f0`` N, ``l_opt`` m (optimal fibre length), ``l_rest`` m (the path's
    length at rest), ``norm_rest`` (normalised fibre length at rest);
    ``curves``: ``(nmuscle, 4)`` MuJoCo's curves per muscle, ``(lmin, lmax,
    fpmax, fvmax)`` (:func:`hybrid.muscles.hill.mujoco_curves_and_slopes`),
    or None: De Groote's (:mod:`hybrid.muscles.hill`)."""

    f0: np.ndarray
    l_opt: np.ndarray
    l_rest: np.ndarray
    norm_rest: np.ndarray
    curves: np.ndarray | None = None

    def normalised(self, length: np.ndarray, rate: np.ndarray):
        """``(l, v)``: normalised fibre length and velocity (``v_max`` units)."""
        lo = np.where(self.l_opt > 0, self.l_opt, 1.0)
        return self.norm_rest + (length - self.l_rest) / lo, rate / (V_MAX * lo)

    def tension(self, activation: np.ndarray, length: np.ndarray, rate: np.ndarray):
        """``(T, c, k)``, each ``(nmuscle,)``: the fibre force ``F0 (a f_L f_V + f_PE)``
        (N), its slope in the length rate (N s/m: the force-velocity damping; 0
        where ``f_V`` is clipped at 0, past the maximum shortening velocity) and
        in the length (N/m, from ``f_L`` and ``f_PE``)."""
        l, v = self.normalised(length, rate)
        lo = np.where(self.l_opt > 0, self.l_opt, 1.0)
        af = self.f0 * activation
        if self.curves is not None:  # MuJoCo's, per muscle
            fl, dfl, fpe, dfpe, fv, dfv = mujoco_curves_and_slopes(l, v, self.curves)
            c = af * fl * dfv / (V_MAX * lo)
        else:
            (fl, dfl), (fpe, dfpe) = (active_force_length_and_slope(l),
                                      passive_force_length_and_slope(l))
            fv = force_velocity(v)
            shortening_limit = fv <= 0.0
            fv = np.maximum(fv, 0.0)
            c = np.where(shortening_limit, 0.0, af * fl * force_velocity_slope(v) / (V_MAX * lo))
        t = af * fl * fv + self.f0 * fpe
        k = (af * dfl * fv + self.f0 * dfpe) / lo
        return t, c, k

    def evaluate(self, activation, length, rate, backend: str = "numpy"):
        """``(T, c, k, l, v)``: :meth:`tension` and :meth:`normalised` together,
        with ``backend = "numba"`` in one compiled call
        (:func:`hybrid.muscles.hill.fibre_force_kernel`, the same formulas)."""
        if backend != "numba":
            return self.tension(activation, length, rate) + self.normalised(length, rate)
        n = len(self.f0)
        out = tuple(np.empty(n) for _ in range(5))
        curves = np.zeros((0, 4)) if self.curves is None else np.asarray(self.curves, float)
        fibre_force_kernel(self.f0, self.l_opt, self.l_rest, self.norm_rest, V_MAX,
                           np.asarray(activation, float), np.asarray(length, float),
                           np.asarray(rate, float), curves, *out)
        return out
