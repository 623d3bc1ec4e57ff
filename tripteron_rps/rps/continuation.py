"""3-RPS forward kinematics along a trajectory: the assembly branch followed sample to sample.

Poses along a trajectory, on the branch of the level home pose. Sample 0 is reached from the
home pose by continuation in the leg lengths (`HOMOTOPY_STEP`). Every `COARSE_STRIDE`-th sample
is solved by one batched Newton from the home pose's linearisation; each sample is then
predicted from the nearest of those (`_predict`: Hermite interpolation with the velocity and
acceleration of `closure.state`) and corrected by a batched Newton, block by block (`BLOCK`
samples). The result is checked for continuity along the trajectory: sample i must lie within
`JUMP_TOL` of the second-order Taylor prediction from sample i - 1, and sample 0 must equal the
continuation's. From the first sample that fails (if any), the rest is swept in warm-started
chunks (`_sweep`): each chunk is predicted from the last accepted sample by the Taylor step and
corrected by a batched Newton; its leading samples within `JUMP_TOL` of their prediction are
accepted (so no sample can jump to another assembly branch), the chunk doubles when all are,
else it restarts after the last accepted one. Arrays are component-first with the samples last
(`geometry.soa`); a pose that cannot be assembled raises `WorkspaceError` at its sample.
"""

from __future__ import annotations

import numpy as np

from ..errors import WorkspaceError
from ..geometry import soa
from ..geometry.soa import dot, quat_mul, rotvec_quat
from .closure import constraint_jacobian, newton, state

JUMP_TOL = 1e-3  # [m] largest accepted predictor-to-solution distance (|dp| + r_p |dtheta|)


CHUNK_MAX = 4096  # samples per batched Newton solve of the sequential sweep


HOMOTOPY_STEP = 1e-2  # [m] of leg length per continuation step from the home pose


COARSE_STRIDE = 16  # samples between the poses solved first, which predict the others


BLOCK = 4096  # samples per block of vectorised work


def _blocks(n, size=BLOCK):
    """Consecutive slices of at most `size` samples covering range(n)."""
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


def _bad_leg(phi):
    """Leg number (str) with the largest closure residual, of one sample's `phi` (6,)."""
    return str(int(np.argmax(np.abs(phi[:3]) + np.abs(phi[3:]))) + 1)


def _singular_leg(params, J):
    """Leg (str) whose closure rows carry most of the smallest left singular vector of J (6, 6)."""
    Js = J.copy()
    Js[:, 3:] /= params.platform_radius
    u = np.linalg.svd(Js)[0][:, -1]
    return str(int(np.argmax(u[:3] ** 2 + u[3:] ** 2)) + 1)


def _home(params):
    """Centroid height h [m] and closure Jacobian (6, 6) of the level home pose."""
    h = np.sqrt(params.home_leg_length**2 - (params.base_radius - params.platform_radius) ** 2)
    _, J, *_ = constraint_jacobian(params, np.array([[0.0, 0.0, h]]), np.eye(3)[None])
    return h, J[0]


def _home_guess(params, d):
    """Poses (p (3, N), e (4, N)) linearised about the level home pose for leg lengths d (3, N)."""
    h, J = _home(params)
    step = np.linalg.solve(J, np.concatenate([np.zeros_like(d), d - params.home_leg_length]))
    return step[:3] + np.array([[0.0], [0.0], [h]]), rotvec_quat(step[3:])


def _first_sample(params, t0, d0):
    """Sample 0 (3, 1), (4, 1) from the level home pose by continuation in the leg lengths."""
    h, _ = _home(params)
    p, e = np.array([[0.0], [0.0], [h]]), np.array([[1.0], [0.0], [0.0], [0.0]])
    home = np.full((3, 1), params.home_leg_length)
    steps = int(np.ceil(np.abs(d0 - home).max() / HOMOTOPY_STEP))
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        p, e, ok, ev = newton(params, p, e, home + s * (d0 - home))
        if not ok[0]:
            raise WorkspaceError("the legs cannot be assembled from the home pose "
                                 "(Newton-Raphson on the closure equations failed)",
                                 t=float(t0), limb=_bad_leg(ev["phi"][:, 0]))
    return p, e


def _taylor(p, e, r, dt):
    """Second-order Taylor prediction of poses a time dt (N,) after (p, e) with rates r."""
    p_pred = p + r["v"] * dt + 0.5 * r["a"] * dt**2
    e_pred = quat_mul(rotvec_quat(r["omega"] * dt + 0.5 * r["alpha"] * dt**2), e)
    return p_pred, e_pred


def _distance(params, p1, e1, p2, e2):
    """Pose distance |p1 - p2| + r_p * (rotation angle between e1 and e2) [m], shape (N,)."""
    rel = quat_mul(e1, e2 * np.array([[1.0], [-1.0], [-1.0], [-1.0]]))
    turn = 2.0 * np.arcsin(np.minimum(np.sqrt(dot(rel[1:], rel[1:])), 1.0))
    dp = p1 - p2
    return np.sqrt(dot(dp, dp)) + params.platform_radius * turn


def _sweep(params, t, d, d_dot, d_ddot, p, e, i):
    """Fill samples i.. of p (3, N), e (4, N) in place by warm-started chunks (module docstring)."""
    n, size = t.size, 8
    while i < n:
        k = min(size, n - i)
        j = i - 1
        r = state(params, d[:, j:i], d_dot[:, j:i], d_ddot[:, j:i], p[:, j:i], e[:, j:i])
        p_pred, e_pred = _taylor(p[:, j:i], e[:, j:i], r, t[i:i + k] - t[j])
        pk, ek, ok, ev = newton(params, p_pred, e_pred, d[:, i:i + k])
        good = ok & (_distance(params, pk, ek, p_pred, e_pred) <= JUMP_TOL)
        m = k if good.all() else int(np.argmin(good))  # leading run of good samples
        if m == 0 and k == 1 and ok[0]:
            m = 1  # one step from the previous sample: the nearest solution is the branch's
        if m == 0:
            if k == 1:
                raise WorkspaceError("the legs cannot be assembled (Newton-Raphson on the "
                                     "closure equations failed)", t=float(t[i]),
                                     limb=_bad_leg(ev["phi"][:, 0]))
            size = max(1, k // 4)
            continue
        p[:, i:i + m], e[:, i:i + m] = pk[:, :m], ek[:, :m]
        i += m
        size = min(2 * size, CHUNK_MAX) if m == k else m


_RATES = ("v", "a", "omega", "alpha")


def _coarse(params, d, d_dot, d_ddot):
    """Every `COARSE_STRIDE`-th sample and the last one, from the home linearisation.

    Returns:
        ``(c, ok, y)``: the coarse sample indices (m,), their convergence mask, and per coarse
        sample the centroid and the quaternion with their first and second time derivatives
        (``e_dot = 1/2 (0, omega) * e``, ``e_ddot = 1/2 (0, alpha) * e - |omega|^2 e / 4``),
        each (7, m): the data of `_hermite`.
    """
    n = d.shape[-1]
    c = np.arange(0, n, COARSE_STRIDE)
    if c[-1] != n - 1:
        c = np.append(c, n - 1)
    p, e, ok, ev = newton(params, *_home_guess(params, d[:, c]), d[:, c])
    r = state(params, d[:, c], d_dot[:, c], d_ddot[:, c], p, e, ev)
    w, al = np.zeros((4, c.size)), np.zeros((4, c.size))
    w[1:], al[1:] = r["omega"], r["alpha"]
    e_dot = 0.5 * quat_mul(w, e)
    e_ddot = 0.5 * quat_mul(al, e) - 0.25 * dot(r["omega"], r["omega"]) * e
    y = tuple(np.concatenate(parts) for parts in ((p, e), (r["v"], e_dot), (r["a"], e_ddot)))
    return c, ok, y


def _hermite(s, h, y0, y1):
    """Quintic Hermite interpolation at s = (t - t0)/h in [0, 1], shape (k, n).

    From (value, first and second time derivatives) at t0 (y0) and t1 = t0 + h (y1), each a
    triple of (k, n) arrays; exact for polynomials of degree 5.
    """
    s2 = s * s
    s3 = s2 * s
    s4, s5 = s3 * s, s3 * s2
    b = (1 - 10 * s3 + 15 * s4 - 6 * s5, h * (s - 6 * s3 + 8 * s4 - 3 * s5),
         h * h * (0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5), 10 * s3 - 15 * s4 + 6 * s5,
         h * (-4 * s3 + 7 * s4 - 3 * s5), h * h * (0.5 * s3 - s4 + 0.5 * s5))
    return (b[0] * y0[0] + b[1] * y0[1] + b[2] * y0[2] + b[3] * y1[0] + b[4] * y1[1]
            + b[5] * y1[2])


def _predict(params, t, d, coarse, sl):
    """Initial poses of samples `sl`: interpolated between the enclosing coarse poses.

    Quintic Hermite in time (positions, velocities and accelerations at both ends) of the
    centroid and of the quaternion's components, normalised: for a smooth trajectory its
    error is O(h^6), so most samples start closed to round-off. The home linearisation where
    a coarse pose failed, or everywhere for short trajectories (``coarse=None``).
    """
    if coarse is None:
        return _home_guess(params, d[:, sl])
    c, ok, y = coarse
    i = np.arange(sl.start, sl.stop)
    m = np.minimum(np.searchsorted(c, i, side="right") - 1, len(c) - 2)
    t0, h = t[c[m]], t[c[m + 1]] - t[c[m]]
    y0 = tuple(a[:, m] for a in y)
    y1 = tuple(a[:, m + 1] for a in y)
    flip = np.where((y0[0][3:] * y1[0][3:]).sum(axis=0) < 0.0, -1.0, 1.0)  # e and -e alike
    for a in y1:
        a[3:] *= flip
    z = _hermite((t[i] - t0) / h, h, y0, y1)
    p, e = z[:3], z[3:]
    e /= np.sqrt(dot(e[:3], e[:3]) + e[3] ** 2)
    bad = ~(ok[m] & ok[m + 1])
    if bad.any():
        p[:, bad], e[:, bad] = _home_guess(params, d[:, i[bad]])
    return p, e


def _store(r, sl, n, block):
    """Write the arrays of `block` (samples last) into columns `sl` of the (..., N) arrays of r."""
    for key, val in block.items():
        if key not in r:
            r[key] = np.empty(val.shape[:-1] + (n,))
        r[key][..., sl] = val


def _poses(params, t, d, d_dot, d_ddot, lean=False):
    """Poses on component-first leg data (3, N): (p (3, N), e (4, N), `state`)."""
    p0, e0 = _first_sample(params, t[0], d[:, :1])
    n = t.size
    coarse = _coarse(params, d, d_dot, d_ddot) if n >= 2 * COARSE_STRIDE else None
    p, e, good, r = np.empty((3, n)), np.empty((4, n)), np.empty(n, dtype=bool), {}
    for sl in _blocks(n):
        p[:, sl], e[:, sl], good[sl], ev = newton(params, *_predict(params, t, d, coarse, sl),
                                                   d[:, sl])
        _store(r, sl, n, state(params, d[:, sl], d_dot[:, sl], d_ddot[:, sl], p[:, sl],
                                e[:, sl], ev, lean))
    good[0] &= _distance(params, p[:, :1], e[:, :1], p0, e0)[0] <= 1e-9
    if good.all():
        for sl in _blocks(n):
            cur = slice(max(sl.start, 1), sl.stop)
            prev = slice(cur.start - 1, cur.stop - 1)
            p_pred, e_pred = _taylor(p[:, prev], e[:, prev], {k: r[k][:, prev] for k in _RATES},
                                     t[cur] - t[prev])
            good[cur] &= _distance(params, p[:, cur], e[:, cur], p_pred, e_pred) <= JUMP_TOL
    if not good.all():
        i = int(np.argmin(good))
        if i == 0:
            p[:, :1], e[:, :1], i = p0, e0, 1
        _sweep(params, t, d, d_dot, d_ddot, p, e, i)
        for sl in _blocks(n):
            _store(r, sl, n, state(params, d[:, sl], d_dot[:, sl], d_ddot[:, sl], p[:, sl],
                                    e[:, sl], None, lean))
    e *= np.where(e[0] < 0.0, -1.0, 1.0)
    r["p"], r["e"] = p, e
    return p, e, r


_MATRICES = ("R",)


def _samples_first(r):
    """A dict of component-first arrays in the public samples-first layout."""
    return {k: (v if np.ndim(v) < 2 else soa.to_samples_first(v, "matrix" if k in _MATRICES
                                                               else "vector"))
            for k, v in r.items()}
