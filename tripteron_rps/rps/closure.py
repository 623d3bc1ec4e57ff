"""The closure equations (16) of the 3-RPS at given poses, and everything solved with them.

Rahmani Hanzaki and Yoosefi's constraint equations, written on the platform pose (p, R)
(errata R2): per leg k, ``u_k . (B_k - A_k) = 0`` and ``|B_k - A_k| - d_k = 0`` with
``B_k = p + R b_k``. Here: their residuals, the Jacobian J (6 x 6) and every solve with it in
closed form (`factorize`, `solve_jacobian`: exact, no LAPACK call per sample, det J with it),
the singularity measure, a batched Newton-Raphson and the velocities and accelerations.
`tripteron_rps.rps.kinematics` follows the poses along a trajectory with these.

Arrays are component-first with the samples last (`tripteron_rps.geometry.soa`): a pose is
p (3, N) and R (3, 3, N) or e (4, N), leg data are (3 legs, N), per-leg vectors (3, 3 legs, N).
"""

from __future__ import annotations

import numpy as np

from ..geometry import soa
from ..geometry.soa import cross, dot, matvec, matvec_t, quat_mul, quat_to_rot, rotvec_quat

CLOSURE_TOL = 1e-14  # [m] Newton stops when every closure residual is below this ...
POLISH_STEP = 1e-8  # [m] ... and its last step was at most this (else one more step),
ROUND_OFF = 2.5e-16  # [m] or at once when below this: a few ulp of the 0.3 m legs, exact
MAX_ITER = 12  # Newton iterations per attempt
_NEXT = [1, 2, 0]  # leg k + 1 (cyclic)


_CONSTS = {}  # id(params) -> (params, constants); the reference keeps the id unique


def constants(params):
    """Geometry constants of `params`, computed once per parameter object.

    Returns:
        dict: ``A``, ``b`` (platform frame), ``u`` component-first (3, 3 legs, 1); ``H`` (3, 3)
        the inverse of the ball triangle's ``sum |rho_k|^2 1 - rho_k rho_k^T`` about its
        centroid (platform frame), used by `solve_jacobian`.
    """
    hit = _CONSTS.get(id(params))
    if hit is not None and hit[0] is params:
        return hit[1]
    rho_b = params.platform_points - params.platform_points.mean(axis=0)
    G = sum(r @ r * np.eye(3) - np.outer(r, r) for r in rho_b)
    out = {"A": soa.rows(params.base_points), "b": soa.rows(params.platform_points),
           "u": soa.rows(params.revolute_axes), "H": np.linalg.inv(G)}
    if len(_CONSTS) > 16:
        _CONSTS.clear()
    _CONSTS[id(params)] = (params, out)
    return out


def closure(params, p, R, d):
    """Closure residuals of eq. (16) at poses p (3, N), R (3, 3, N) for leg lengths d (3, N).

    Returns:
        dict: ``phi`` (6, N) [m] (planarity 1..3, length 1..3), ball centres ``B``, unit leg
        axes ``x``, ``rb`` = R b_k (3, 3, N) (components, legs, samples), and ``R``.
    """
    k = constants(params)
    A, b, u = k["A"], k["b"], k["u"]
    rb = R[:, 0, None] * b[0] + R[:, 1, None] * b[1]
    if np.any(b[2]):
        rb = rb + R[:, 2, None] * b[2]
    B = p[:, None] + rb
    leg = B - A
    length = np.sqrt(dot(leg, leg))
    phi = np.empty((6,) + length.shape[1:])
    phi[:3] = dot(u, leg)
    phi[3:] = length - d
    return {"phi": phi, "B": B, "x": leg / length, "rb": rb, "R": R}


def jacobian(params, x, rb):
    """Closure Jacobian J (N, 6, 6) (samples first) with ``d phi = J [dp; dtheta]``."""
    u = constants(params)["u"]
    J = np.empty(x.shape[-1:] + (6, 6))
    J[:, :3, :3], J[:, :3, 3:] = params.revolute_axes, cross(rb, u).T
    J[:, 3:, :3], J[:, 3:, 3:] = x.T, cross(rb, x).T
    return J


def constraint_jacobian(params, p, R):
    """Closure residuals (eq. 16) and their Jacobian on the pose.

    Args:
        params: `RpsParams`.
        p: Platform centroid [m], shape (N, 3).
        R: Platform frame in the world, shape (N, 3, 3).

    Returns:
        ``(phi, J, B, x, rb)``: residuals [m] (N, 6) ordered (planarity 1..3, length 1..3) with
        the lengths |B_k - A_k| in place of ``|B_k - A_k| - d_k`` (the caller subtracts d);
        J (N, 6, 6) with ``d phi = J [dp; dtheta]`` (dtheta a small world-frame rotation);
        ball centres B (N, 3, 3); unit leg axes x (N, 3, 3); ``R b_k`` (N, 3, 3).
    """
    ev = closure(params, soa.to_components_first(p), soa.to_components_first(R, "matrix"), 0.0)
    B, x, rb = (soa.to_samples_first(ev[k]) for k in ("B", "x", "rb"))
    return ev["phi"].T.copy(), jacobian(params, ev["x"], ev["rb"]), B, x, rb


def factorize(params, ev):
    """What `solve_jacobian` needs of J at an evaluated pose `ev` (`closure`), and det J.

    Row pair k of J reads ``u_k . dB_k``, ``x_k . dB_k`` with ``dB_k = dp + dtheta x R b_k``
    the ball displacements, so a solution fixes dB_k up to ``s_k n_k``, ``n_k = u_k x x_k``,
    and the s_k follow from the rigidity of the ball triangle, ``(dB_k - dB_{k+1}) . e_k = 0``
    with the edges ``e_k = R (b_k - b_{k+1})``: a cyclic 3 x 3 system ``a_k s_k - b_k s_{k+1}
    = c_k``, ``a_k = n_k . e_k``, ``b_k = n_{k+1} . e_k``, of determinant
    ``det_s = a_1 a_2 a_3 - b_1 b_2 b_3``; and ``det J = -det_s`` (an identity of the two
    trilinear forms in n_1, n_2, n_3; `tests/test_rps_fast.py` checks it with LAPACK).
    """
    k = constants(params)
    u, x, rb = k["u"], ev["x"], ev["rb"]
    c = dot(u, x)  # u_k . x_k, 0 once the legs are closed
    n = cross(u, x)
    e = rb - rb[:, _NEXT]
    a, b = dot(n, e), dot(n[:, _NEXT], e)
    cbar = rb.mean(axis=1)
    return {"R": ev["R"], "u": u, "x": x, "c": c, "g": 1.0 / (1.0 - c * c), "n": n, "e": e,
            "a": a, "b": b, "det": a[0] * a[1] * a[2] - b[0] * b[1] * b[2], "cbar": cbar,
            "rho": rb - cbar[:, None], "H": k["H"]}


def solve_jacobian(f, r1, r2):
    """``J^-1 [r1; r2]`` in closed form (see `factorize`): (dp, dtheta), each (3, N).

    The ball displacements dB_k = q_k + s_k n_k (q_k in the plane of u_k, x_k with the two
    given components r1_k, r2_k) give the rigid motion: ``dtheta = R H R^T sum rho_k x dB_k``
    (H the inverse of the ball triangle's ``sum |rho|^2 1 - rho rho^T`` about its centroid,
    platform frame), ``dp = mean dB_k - dtheta x mean R b_k``. Samples of singular J come out
    non-finite.
    """
    c, g = f["c"], f["g"]
    q = ((r1 - c * r2) * g) * f["u"] + ((r2 - c * r1) * g) * f["x"]
    cc = -dot(q - q[:, _NEXT], f["e"])
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = f["a"], f["b"], cc
    s = np.empty_like(cc)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / f["det"]
        s[0] = (a1 * a2 * c0 + b0 * a2 * c1 + b0 * b1 * c2) * inv
        s[1] = (b1 * b2 * c0 + a0 * a2 * c1 + a0 * b1 * c2) * inv
        s[2] = (a1 * b2 * c0 + b0 * b2 * c1 + a0 * a1 * c2) * inv
    dB = q + s * f["n"]
    m = cross(f["rho"], dB)
    R = f["R"]
    dth = matvec(R, f["H"] @ matvec_t(R, m[:, 0] + m[:, 1] + m[:, 2]))
    return (dB[:, 0] + dB[:, 1] + dB[:, 2]) / 3.0 - cross(dth, f["cbar"]), dth


def singularity_ratio(params, J, exact=False):
    """sigma_min / sigma_max of J, rotation columns scaled by 1/r_p (dimensionless), shape (N,).

    Exact (SVD) where it matters: elsewhere the cheap lower bound |det J| / |J|_F^6 (from
    sigma_min sigma_max^5 >= |det J| and sigma_max <= |J|_F) is returned when it already
    exceeds `params.singular_tol`, so the singularity decision is exact either way
    (``exact=True``: the SVD value everywhere).
    """
    Js = J.copy()
    Js[:, :, 3:] /= params.platform_radius
    ratio = np.abs(np.linalg.det(Js)) / np.einsum("nij,nij->n", Js, Js) ** 3
    close = np.ones_like(ratio, dtype=bool) if exact else ratio < params.singular_tol
    if close.any():
        s = np.linalg.svd(Js[close], compute_uv=False)
        ratio[close] = s[:, -1] / s[:, 0]
    return ratio


def ratio_bound(params, f, ev):
    """The lower bound of `singularity_ratio` from `factorize`: det J = -det_s, |J|_F closed."""
    u, x, rb, rp = f["u"], ev["x"], ev["rb"], params.platform_radius
    frob = dot(u, u).sum() + dot(x, x).sum(axis=0) + (
        2.0 * dot(rb, rb) - dot(rb, u) ** 2 - dot(rb, x) ** 2).sum(axis=0) / rp**2  # |J_s|_F^2
    return np.abs(f["det"]) / rp**3 / frob**3


def newton(params, p, e, d):
    """Batched Newton-Raphson on eq. (16) from poses p (3, N), e (4, N), leg lengths d (3, N).

    A sample is done when its residuals are at round-off (`ROUND_OFF`), or below `CLOSURE_TOL`
    with a last step of at most `POLISH_STEP` (quadratic convergence: the next step would be
    ~1e-16 m); else it takes one more (polishing) step. Once half of the batch is done, the
    done samples leave it (until then they are polished again, which leaves them done).

    Returns:
        ``(p, e, ok, ev)``: poses, converged mask (N,), and the `closure` evaluation at the
        returned poses.
    """
    n = p.shape[-1]
    p, e = np.array(p, dtype=float), np.array(e, dtype=float)
    ev_out = None  # filled when samples leave the batch
    idx, pa, ea, da = np.arange(n), p, e, d
    last = np.full(n, np.inf)  # size of the last step [m], |dp| + r_p |dtheta| (inf norms)
    for it in range(MAX_ITER + 1):
        ev = closure(params, pa, quat_to_rot(ea), da)
        res = np.abs(ev["phi"]).max(axis=0)
        done = ((res < CLOSURE_TOL) & (last <= POLISH_STEP)) | (res <= ROUND_OFF) | ~np.isfinite(
            res)
        if it == MAX_ITER or done.all():
            if ev_out is None:  # the whole batch at once
                p, e, ev_out = pa, ea, ev
                break
            done[:] = True
        if 2 * done.sum() >= done.size:  # leave the batch (the others are polished again)
            if ev_out is None:
                ev_out = {key: np.empty(val.shape[:-1] + (n,)) for key, val in ev.items()}
            k = idx[done]
            p[:, k], e[:, k] = pa[:, done], ea[:, done]
            for key, val in ev.items():
                ev_out[key][..., k] = val[..., done]
            keep = ~done
            if not keep.any():
                break
            idx, pa, ea, da, last = idx[keep], pa[:, keep], ea[:, keep], da[:, keep], last[keep]
            ev = {key: val[..., keep] for key, val in ev.items()}
        dp, dth = solve_jacobian(factorize(params, ev), -ev["phi"][:3], -ev["phi"][3:])
        pa = pa + dp
        ea = quat_mul(rotvec_quat(dth), ea)
        ea /= np.sqrt(ea[0] ** 2 + dot(ea[1:], ea[1:]))
        last = np.abs(dp).max(axis=0) + params.platform_radius * np.abs(dth).max(axis=0)
    phi = ev_out["phi"]
    ok = np.all(np.isfinite(phi), axis=0) & (np.abs(phi).max(axis=0) < CLOSURE_TOL)
    return p, e, ok, ev_out


LEAN = ("p", "e", "v", "omega", "a", "alpha", "B", "x", "theta_dot", "theta_ddot", "ratio")


def state(params, d, d_dot, d_ddot, p, e, ev=None, lean=False):
    """Rates and every per-leg quantity at solved poses (eq. 16 differentiated once, twice).

    ``J [v; omega] = [0; d_dot]`` and ``J [a; alpha] = [-u.(w x (w x Rb)); d_ddot
    - (|B_dot|^2 - d_dot^2)/d - x.(w x (w x Rb))]`` (velocity-product terms; v, a of the
    centroid), both by `solve_jacobian`. All arrays component-first; `ev` is the `closure`
    evaluation at (p, e) if known.

    Returns:
        dict of the `kinematics` entries except t, d, rates of d and J (``ratio``: the lower
        bound of `singularity_ratio`), plus ``rb`` (3, 3, N); only the `LEAN` ones (what the
        model needs) if `lean`.
    """
    if ev is None:
        ev = closure(params, p, quat_to_rot(e), d)
    f = factorize(params, ev)
    u, x, rb = f["u"], ev["x"], ev["rb"]
    v, w = solve_jacobian(f, np.zeros_like(d), d_dot)
    w_rb = cross(w[:, None], rb)
    B_dot = v[:, None] + w_rb
    cent = cross(w[:, None], w_rb)  # w x (w x R b_k), (3, 3, N)
    a, al = solve_jacobian(f, -dot(u, cent),
                   d_ddot - (dot(B_dot, B_dot) - d_dot**2) / d - dot(x, cent))
    B_ddot = a[:, None] + cross(al[:, None], rb) + cent
    x_dot = (B_dot - d_dot * x) / d
    x_ddot = (B_ddot - d_ddot * x - 2.0 * d_dot * x_dot) / d
    out = {"p": p, "e": e, "R": ev["R"], "v": v, "omega": w, "a": a, "alpha": al,
           "B": ev["B"], "B_dot": B_dot, "B_ddot": B_ddot, "x": x, "x_dot": x_dot,
           "x_ddot": x_ddot, "theta_dot": dot(u, cross(x, x_dot)),
           "theta_ddot": dot(u, cross(x, x_ddot)), "ratio": ratio_bound(params, f, ev),
           "closure": ev["phi"], "rb": rb}
    return {k: out[k] for k in LEAN} if lean else out


def pose_rates(params, p, R, d, d_dot, d_ddot):
    """Platform velocity and acceleration from the leg rates (eq. 16 differentiated once, twice).

    ``J [v; omega] = [0; d_dot]`` and ``J [a; alpha] = [-u.(w x (w x Rb)); d_ddot
    - (|B_dot|^2 - d_dot^2)/d - x.(w x (w x Rb))]`` (velocity-product terms; v, a of the centroid).

    Returns:
        dict of v, omega, a, alpha (N, 3) (centroid), the Jacobian J (N, 6, 6), the closure
        residuals phi (N, 6), and per leg B, x, R b_k, B_dot (N, 3, 3).
    """
    cf = soa.to_components_first
    ev = closure(params, cf(p), cf(R, "matrix"), cf(d))
    s = state(params, cf(d), cf(d_dot), cf(d_ddot), None, None, ev)
    out = {k: soa.to_samples_first(s[k]) for k in
           ("v", "omega", "a", "alpha", "B", "x", "rb", "B_dot")}
    return {**out, "J": jacobian(params, ev["x"], ev["rb"]), "phi": ev["phi"].T.copy()}


__all__ = ["CLOSURE_TOL", "LEAN", "closure", "constants", "constraint_jacobian", "factorize",
           "jacobian", "newton", "pose_rates", "ratio_bound", "singularity_ratio",
           "solve_jacobian", "state"]
