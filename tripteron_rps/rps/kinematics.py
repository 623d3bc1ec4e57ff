"""3-RPS forward kinematics from the leg lengths: pose, velocities and accelerations.

Geometry (models/rps/rps.yaml, docs/columns.md): leg k joins the base revolute centre A_k
(axis u_k, tangent to the base circle) to the ball centre ``B_k = p + R b_k`` of the platform
(b_k in the platform frame, R the platform frame in the world), with length ``d_k = |B_k - A_k|``
and its axis ``x_k = (B_k - A_k) / d_k`` normal to u_k. The constraint equations (16) of
Rahmani Hanzaki and Yoosefi, written on the pose (p, R) instead of the paper's 14 link
coordinates (errata R2), are per leg

    u_k . (B_k - A_k) = 0   (the leg stays in its revolute's plane),
    |B_k - A_k| - d_k = 0   (its length).

They are solved by Newton-Raphson, batched over samples and warm-started along the trajectory;
the platform's unit quaternion is updated multiplicatively, so |e| = 1 holds to round-off.
The equations, their Jacobian (solved in closed form), the Newton iteration and the rates are
in `closure`; `continuation` follows the assembly branch along a trajectory (continuation
from home, coarse-to-fine prediction, continuity check, sequential sweep); this module gives
the poses and rates of a trajectory, its workspace check and singularity measure.

Internally the arrays are component-first with the samples last (`geometry.soa`) and the
work is done in blocks of `continuation.BLOCK` samples; the public functions take and return the
samples-first layout of the package.
"""

from __future__ import annotations

import numpy as np

from ..errors import WorkspaceError
from ..geometry import soa
from .closure import constraint_jacobian, jacobian, pose_rates, singularity_ratio
from .continuation import _poses, _samples_first, _singular_leg


def check_leg_lengths(params, t, d):
    """WorkspaceError at the first sample with a leg outside (L_upper, L_lower + L_upper].

    Args:
        params: `RpsParams`.
        t: Sample times [s], shape (N,).
        d: Leg lengths [m], shape (N, 3).
    """
    lo, hi = params.upper.length, params.upper.length + params.lower.length
    bad = (d <= lo) | (d > hi) | ~np.isfinite(d)
    if bad.any():
        i = int(np.argmax(bad.any(axis=1)))
        k = int(np.argmax(bad[i]))
        raise WorkspaceError(f"leg length {d[i, k]:.6g} m outside the workspace "
                             f"({lo:.6g}, {hi:.6g}] m", t=float(t[i]), limb=str(k + 1))


def kinematics(params, t, d, d_dot, d_ddot):
    """Every position, velocity and acceleration the dynamics needs, shape-documented below.

    Args:
        params: `RpsParams`.
        t: Sample times [s], shape (N,).
        d, d_dot, d_ddot: Leg lengths [m] and their rates, shape (N, 3).

    Returns:
        dict with the platform ``p, e, R, v, omega, a, alpha`` (centroid; (N, 3), (N, 4),
        (N, 3, 3)); per leg k (axis 1): ``B, B_dot, B_ddot`` ball centres, ``x, x_dot, x_ddot``
        unit leg axes, ``theta_dot, theta_ddot`` (N, 3) rates of the revolutes about u_k
        [rad/s, rad/s^2]; ``ratio`` (N,) the singularity measure (`singularity_ratio`, a lower
        bound where far from the threshold); ``J`` (N, 6, 6) the closure Jacobian;
        ``closure`` (N, 6) residuals; ``rb`` (N, 3, 3) the ball centres from the centroid;
        and the inputs ``t, d, d_dot, d_ddot``.

    Raises:
        WorkspaceError: leg length out of range, no assembly, singular pose (first sample).
    """
    kin = _kinematics(params, t, d, d_dot, d_ddot)
    J = jacobian(params, kin["x"], kin["rb"])
    kin = _samples_first(kin)
    kin["J"] = J
    return kin


def _solve(params, t, d, d_dot, d_ddot, lean=False):
    """Leg-length check and `_poses` on samples-first inputs: (t, inputs (3, N), p, rates)."""
    t = np.asarray(t, dtype=float)
    d = np.asarray(d, dtype=float)
    check_leg_lengths(params, t, d)
    cf = soa.to_components_first
    dc = cf(d)
    dd, ddd = (np.zeros_like(dc) if x is None else cf(np.asarray(x, dtype=float))
               for x in (d_dot, d_ddot))
    p, _, r = _poses(params, t, dc, dd, ddd, lean)
    return t, (dc, dd, ddd), p, r


def _head(x, j):
    """The first j samples of x (None stays None)."""
    return None if x is None else np.asarray(x)[:j]


def _kinematics(params, t, d, d_dot, d_ddot, lean=False):
    """`kinematics` component-first (leg data (3, N)) and without J: the model's path.

    With `lean`, only the entries the dynamics needs (`LEAN`; R from e per block). The
    workspace decision (`check_workspace`) is taken here: leg lengths first (any sample), then
    the first bad sample is named, so when the assembly fails at a sample (a fold, where the
    measure has gone to 0), the samples before it are checked for a singular pose first.
    """
    check_leg_lengths(params, np.asarray(t, dtype=float), np.asarray(d, dtype=float))
    try:
        t, (dc, dd, ddd), p, r = _solve(params, t, d, d_dot, d_ddot, lean)
    except WorkspaceError as exc:  # no assembly at exc.t
        j = 0 if exc.t is None else int(np.searchsorted(np.asarray(t, dtype=float), exc.t))
        if j > 0:  # raises at an earlier singular sample, if any
            _kinematics(params, t[:j], d[:j], _head(d_dot, j), _head(d_ddot, j), lean)
        raise
    ratio = r["ratio"]
    close = ratio < params.singular_tol
    if close.any():  # exact where it decides, as `singularity_ratio`
        J = jacobian(params, r["x"][..., close], r["B"][..., close] - p[:, None, close])
        ratio[close] = singularity_ratio(params, J, exact=True)
    bad = (ratio < params.singular_tol) | (p[2] <= 0.0)
    if bad.any():
        i = int(np.argmax(bad))
        if p[2, i] <= 0.0:
            raise WorkspaceError(f"platform centroid at z = {p[2, i]:.6g} m, not above the base",
                                 t=float(t[i]), limb=str(int(np.argmin(r["B"][2, :, i])) + 1))
        J = jacobian(params, r["x"][..., i:i + 1], r["B"][..., i:i + 1] - p[:, None, i:i + 1])[0]
        raise WorkspaceError(f"singular pose: sigma_min/sigma_max = {ratio[i]:.3g} < threshold "
                             f"{params.singular_tol:.3g} (singular_tol; the platform's closure "
                             "Jacobian)", t=float(t[i]), limb=_singular_leg(params, J))
    return {"t": t, "d": dc, "d_dot": dd, "d_ddot": ddd, **r}


def singularity_measure(params, t, d, d_dot=None, d_ddot=None):
    """Distance of each pose from a singularity, the one definition of every 3-RPS model.

    The passive block of the 3-RPS is the closure Jacobian J of eq. (16) on the platform pose
    (`rps.closure.jacobian`, ``d phi = J [dp; dtheta]`` at fixed leg lengths): the measure is
    its sigma_min / sigma_max with the rotation measured as r_p dtheta (the balls'
    displacement; `singularity_ratio`), dimensionless, 0 exactly where the platform gains a
    motion at locked legs (and the actuator forces become unbounded), at the assembly's poses
    (`continuation`, the analytical forward kinematics).

    Args:
        params: `RpsParams`.
        t: Sample times [s], shape (N,).
        d: Leg lengths [m], shape (N, 3); d_dot, d_ddot: their rates (None: zeros), which only
            seed the pose prediction.

    Returns:
        Shape (N,) [-].

    Raises:
        WorkspaceError: a leg length outside the workspace, or no assembly.
    """
    _, _, p, r = _solve(params, t, d, d_dot, d_ddot, lean=True)
    return singularity_ratio(params, jacobian(params, r["x"], r["B"] - p[:, None]), exact=True)


def check_workspace(params, t, d, d_dot=None, d_ddot=None):
    """Raise `WorkspaceError` at the first sample outside the workspace or singular.

    The accept/reject decision of every 3-RPS model (analytic, Pinocchio, MuJoCo): a leg length
    outside (L_upper, L_lower + L_upper], no assembly, the centroid not above the base, or
    `singularity_measure` below ``params.singular_tol`` (the message gives its value).

    Args:
        params: `RpsParams`.
        t: Sample times [s], shape (N,).
        d, d_dot, d_ddot: Leg lengths [m] and their rates, shape (N, 3) (None: zeros).
    """
    _kinematics(params, t, d, d_dot, d_ddot, lean=True)


__all__ = ["check_workspace", "constraint_jacobian", "kinematics", "pose_rates",
           "singularity_measure", "singularity_ratio"]
