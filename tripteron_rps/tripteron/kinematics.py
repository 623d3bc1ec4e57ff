"""Tripteron inverse kinematics of position, velocity and acceleration (paper 1, eqs. 5-47).

A. Arian, B. Danaei, M. Tale-Masouleh, "Kinematic and Dynamic Analyses of Tripteron ...
through Newton-Euler Approach", AUT J. Model. Simul. Eng. 50(1) (2018) 61-70, section 3.

One code path serves the three limbs i = x, y, z, written with the rail axis e_i, the rail
base point b_i, the EE-joint offset c_i and the elbow branch sign s_i of `TripteronLimb`
(the paper writes each limb out with i, j, k; its per-limb forms are special cases):

* slider coordinate p_i = r.e_i - b_i.e_i (eqs. 6, 12, 13), slider revolute R1_i = b_i + p_i e_i;
* lambda_i = (r - c_i) - R1_i, from R1_i to the EE joint (eqs. 8, 18, 19; corrected: E2);
* upper link u_i = |u| (cos th lambda_hat + s_i sin th (e_i x lambda_hat)), th = acos((|lambda|^2
  + u^2 - l^2) / (2 u |lambda|)) (law of cosines, eqs. 2, 9, 10, 14-17; corrected: E1), the
  elbow R2_i = R1_i + u_i and the lower link l_i = lambda_i - u_i (eqs. 7, 11, 20, 21; E3);
* link rates about +e_i (eqs. 22-31, labels corrected: E4) and accelerations (eqs. 32-35,
  40-43, E4); CoM accelerations (eqs. 36, 37, 44-47, without the extra length factor: E5).

Errata numbers refer to `docs/errata.md`. Internally every vector is stored
component-major, shape (3, n_limbs, n_samples), so that the three limbs and all samples are
processed by one numpy operation; the public `kinematics` returns sample-major views.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WorkspaceError

Z_UP = np.array([0.0, 0.0, 1.0]).reshape(3, 1, 1)  # world +z, component-major


def cross3(a, b):
    """Cross product of component-major arrays: shape (3, ...) each, broadcast."""
    return np.stack((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]))


def dot3(a, b):
    """Dot product of component-major arrays, shape (3, ...) -> (...)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def limb_constants(params):
    """Per-limb constants, component-major and broadcastable over samples.

    Args:
        params: `TripteronParams`.

    Returns:
        (e, b, c, s): rail axes e_i [-], base points b_i [m], EE-joint offsets c_i [m], each of
        shape (3, n_limbs, 1), and the elbow signs s_i, shape (n_limbs, 1).
    """
    def stack(attr):
        return np.array([getattr(limb, attr) for limb in params.limbs], dtype=float).T[:, :, None]

    s = np.array([float(limb.elbow_sign) for limb in params.limbs])[:, None]
    return stack("axis"), stack("b"), stack("c"), s


def _raise_first(bad, t, params, message):
    """Raise `WorkspaceError` for the first sample (any limb) flagged in `bad` (n_limbs, N)."""
    n = int(np.argmax(bad.any(axis=0)))
    k = int(np.argmax(bad[:, n]))
    t_bad = None if t is None else float(np.asarray(t)[n])
    raise WorkspaceError(message(k, n) + f" (sample {n})", t=t_bad, limb=params.limbs[k].name)


def _elbow(params, lam_norm):
    """Elbow geometry of each limb from |lambda_i| (law of cosines), shape (n_limbs, N) each.

    With phi_i the angle between u_i and l_i (0: stretched, pi: folded), |lambda|^2 = u^2 + l^2
    + 2 u l cos(phi), so ``1 - cos phi = (u + l - |lambda|)(u + l + |lambda|) / (2 u l)`` and
    ``1 + cos phi = (|lambda| - |u - l|)(|lambda| + |u - l|) / (2 u l)``, both free of
    cancellation near their zero.

    Returns:
        (unreachable, measure): |lambda_i| outside [|u - l|, u + l] (or 0), and the
        singularity measure of `singularity_measure` (NaN where unreachable).
    """
    len_u, len_l = params.upper.length, params.lower.length
    two_ul = 2.0 * len_u * len_l
    one_minus = (len_u + len_l - lam_norm) * (len_u + len_l + lam_norm) / two_ul
    one_plus = (lam_norm - abs(len_u - len_l)) * (lam_norm + abs(len_u - len_l)) / two_ul
    unreachable = ~((one_minus >= 0.0) & (one_plus >= 0.0)) | (lam_norm == 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        measure = np.sqrt(np.minimum(one_minus, one_plus) / np.maximum(one_minus, one_plus))
    return unreachable, np.where(unreachable, np.nan, measure)


def _limb_vectors(params, r):
    """Slider coordinate, R1, EE joint, lambda and |lambda| of each limb at EE positions r.

    Args:
        r: (3, 1, N) component-major [m].

    Returns:
        (p (n_limbs, N), r1 (3, n_limbs, N), q_ee (3, 1, N), lam (3, n_limbs, N),
        |lam| (n_limbs, N)).
    """
    e, b, c, _ = limb_constants(params)
    # eqs. (6), (12), (13): slider coordinates.
    p = dot3(r, e) - dot3(b, e)
    r1 = b + p * e
    q_ee = r - c
    lam = q_ee - r1  # eqs. (8), (18), (19), corrected (E2): lambda_i = r - c_i - R1_i
    return p, r1, q_ee, lam, np.sqrt(dot3(lam, lam))


def _lambda_norm(params, r):
    """|lambda_i| of `_limb_vectors` at EE positions r (N, 3) [m], shape (n_limbs, N)."""
    return _limb_vectors(params, np.ascontiguousarray(np.asarray(r, dtype=float).T)[:, None])[4]


def singularity_measure(params, r):
    """Distance of each limb from its elbow singularity, the one definition of every model.

    Limb i's passive joints turn its upper and lower links about +e_i at omega_u, omega_l; the
    EE joint then moves relative to the slider by ``omega_u e x u + omega_l e x l`` (eqs. 22-31).
    In the links' tip speeds (|u| omega_u, |l| omega_l) this passive block is the 2 x 2 matrix
    B_i = [e x u_hat, e x l_hat] of two unit columns in the limb's plane, with singular values
    ``sqrt(1 +- |cos phi|)`` (phi the elbow angle between u_i and l_i), so the measure is

        sigma_min / sigma_max = sqrt((1 - |cos phi|) / (1 + |cos phi|)) = tan(phi' / 2),

    phi' = min(phi, pi - phi) the angle from the nearer singular configuration (stretched,
    phi = 0, or folded, phi = pi): 1 at a right-angle elbow, 0 at a singularity, ~phi'/2 near
    it. The actuator force that holds a load across the limb grows like 1 / sin(phi) and the
    round-off of a computed force like eps / measure^2 (docs/singularity.md).

    Args:
        params: `TripteronParams`.
        r: EE positions [m], shape (N, 3).

    Returns:
        Shape (N, 3): the measure of limbs x, y, z [-]; NaN where the limb cannot reach r.
    """
    return _elbow(params, _lambda_norm(params, r))[1].T


def check_workspace(params, r, t=None, lam_norm=None):
    """Raise `WorkspaceError` at the first sample that is unreachable or singular.

    The accept/reject decision of every Tripteron model (analytic, Pinocchio, MuJoCo): a limb
    cannot reach r, or its `singularity_measure` is below ``params.singular_tol``.

    Args:
        params: `TripteronParams`.
        r: EE positions [m], shape (N, 3).
        t: Sample times [s], shape (N,), to name the first bad sample.
        lam_norm: |lambda_i| (n_limbs, N) if already computed (`ik_internal`).
    """
    lam_norm = _lambda_norm(params, r) if lam_norm is None else lam_norm
    unreachable, measure = _elbow(params, lam_norm)
    bad = unreachable | ~(measure >= params.singular_tol)
    if bad.any():
        len_u, len_l, tol = params.upper.length, params.lower.length, params.singular_tol
        _raise_first(bad, t, params, lambda k, n: (
            f"EE joint out of reach: |lambda| = {lam_norm[k, n]:.9g} m outside "
            f"[|u - l|, u + l] = [{abs(len_u - len_l):.9g}, {len_u + len_l:.9g}] m"
            if unreachable[k, n] else
            f"singular pose: elbow sigma_min/sigma_max = {measure[k, n]:.3g} < threshold "
            f"{tol:.3g} (singular_tol; elbow {np.degrees(2.0 * np.arctan(measure[k, n])):.3g} "
            "deg from stretched or folded)"))


def ik_internal(params, r, rd, rdd, t=None, full=True):
    """Inverse kinematics, component-major (the work horse of `kinematics` and the dynamics).

    Args:
        params: `TripteronParams`.
        r, rd, rdd: EE position [m], velocity [m/s], acceleration [m/s^2] in the world frame,
            each of shape (N, 3).
        t: Sample times [s], shape (N,), only used to locate errors.
        full: False returns only what the dynamics needs (``e rdd pdd u l l_hat alpha_u
            alpha_l a_u a_l``).

    Returns:
        dict of component-major arrays: vectors (3, n_limbs, N), scalars (n_limbs, N); keys as
        the fields of `TripteronKinematics`, plus ``e`` (3, n_limbs, 1) and ``rdd`` (3, 1, N).

    Raises:
        WorkspaceError: |lambda_i| > u + l or < |u - l| (unreachable), or the elbow is
            singular (`singularity_measure` < params.singular_tol, `check_workspace`); `t` and
            `limb` name the first.
    """
    e, _, _, s = limb_constants(params)
    len_u, len_l = params.upper.length, params.lower.length
    r, rd, rdd = (np.ascontiguousarray(np.asarray(x, dtype=float).T)[:, None, :]
                  for x in (r, rd, rdd))
    p, r1, q_ee, lam, lam_norm = _limb_vectors(params, r)
    # eqs. (23), (26), (27) and (33), (38), (39): the slider rates.
    pd, pdd = dot3(rd, e), dot3(rdd, e)
    check_workspace(params, None, t, lam_norm)  # the models' one accept/reject decision
    # eqs. (2), (9), (16), (17): law of cosines, angle between lambda_i and u_i.
    cos_th = (lam_norm**2 + len_u**2 - len_l**2) / (2.0 * len_u * lam_norm)
    sin_th = np.sqrt(np.maximum(1.0 - cos_th**2, 0.0))
    sin_elbow = lam_norm * sin_th / len_l  # |sin| of the angle between u_i and l_i
    lam_hat = lam / lam_norm
    # eqs. (10), (14), (15), corrected (E1): u_i turned from lambda_i by s_i*th about +e_i.
    u = len_u * (cos_th * lam_hat + (s * sin_th) * cross3(e, lam_hat))
    l = lam - u  # eqs. (7), (11), (20), (21), corrected (E3)
    # (e x u).l = e.(u x l) = -s |u| |lambda| sin th; (e x l).u = -(e x u).l.
    den_l = s * len_u * lam_norm * sin_th
    e_x_u, e_x_l = cross3(e, u), cross3(e, l)
    # eqs. (24), (25), (28)-(31), labels corrected (E4): rates about +e_i [rad/s].
    omega_u = -dot3(rd, l) / den_l
    omega_l = dot3(rd, u) / den_l
    # eqs. (34), (35), (40)-(43), labels corrected (E4) [rad/s^2].
    u_dot_l = dot3(u, l)
    wu2, wl2 = omega_u**2, omega_l**2
    alpha_u = -(dot3(rdd, l) + wu2 * u_dot_l + wl2 * len_l**2) / den_l
    alpha_l = (dot3(rdd, u) + wu2 * len_u**2 + wl2 * u_dot_l) / den_l
    gu, gl = params.upper.com_ratio, params.lower.com_ratio
    u_dd = alpha_u * e_x_u - wu2 * u  # d2u/dt2, as under eq. (32)
    slider_a = pdd * e
    out = dict(
        e=e, rdd=rdd, pdd=pdd, u=u, l=l, l_hat=l / len_l, alpha_u=alpha_u, alpha_l=alpha_l,
        # eqs. (36), (37), (44)-(47), corrected (E5): no extra length factor.
        a_u=slider_a + gu * u_dd, a_l=slider_a + u_dd + gl * (alpha_l * e_x_l - wl2 * l),
    )
    if full:
        u_d, l_d = omega_u * e_x_u, omega_l * e_x_l  # du/dt, dl/dt
        slider_v = pd * e
        out.update(
            p=p, pd=pd, r1=r1, r2=r1 + u, q_ee=np.broadcast_to(q_ee, r1.shape), u_hat=u / len_u,
            sin_elbow=sin_elbow, omega_u=omega_u, omega_l=omega_l,
            com_u=r1 + gu * u, com_l=r1 + u + gl * l,
            v_u=slider_v + gu * u_d, v_l=slider_v + u_d + gl * l_d,
        )
    return out


@dataclass(frozen=True)
class TripteronKinematics:
    """Per-limb inverse kinematics over N samples, limbs in the order x, y, z.

    Vectors have shape (3 limbs, N, 3) in the world frame; scalars shape (3 limbs, N).
    Angular velocities and accelerations are the scalar rates about the limb's rail axis
    +e_i (the link's angular velocity vector is ``omega * e_i``).

    Attributes:
        p, pd, pdd: Slider coordinate p_i [m] and its rates [m/s], [m/s^2].
        r1: Slider revolute centre R1_i [m] (also the slider's CoM).
        r2: Elbow centre R2_i = R1_i + u_i [m].
        q_ee: EE-joint centre r - c_i [m].
        u, l: Upper and lower link vectors u_i (R1 to R2), l_i (R2 to EE joint) [m].
        u_hat, l_hat: Their unit vectors [-].
        sin_elbow: |sin| of the angle between u_i and l_i [-].
        omega_u, omega_l: Link angular rates about +e_i [rad/s].
        alpha_u, alpha_l: Link angular accelerations about +e_i [rad/s^2].
        com_u, com_l: Link CoM positions [m].
        v_u, v_l: Link CoM velocities [m/s].
        a_u, a_l: Link CoM accelerations [m/s^2].
    """

    p: np.ndarray
    pd: np.ndarray
    pdd: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    q_ee: np.ndarray
    u: np.ndarray
    l: np.ndarray
    u_hat: np.ndarray
    l_hat: np.ndarray
    sin_elbow: np.ndarray
    omega_u: np.ndarray
    omega_l: np.ndarray
    alpha_u: np.ndarray
    alpha_l: np.ndarray
    com_u: np.ndarray
    com_l: np.ndarray
    v_u: np.ndarray
    v_l: np.ndarray
    a_u: np.ndarray
    a_l: np.ndarray


def kinematics(params, r, rd, rdd, t=None):
    """Inverse kinematics of position, velocity and acceleration (eqs. 5-47, corrected).

    Args:
        params: `TripteronParams`.
        r, rd, rdd: EE position [m], velocity [m/s], acceleration [m/s^2], shape (N, 3) each.
        t: Sample times [s], shape (N,), used only to name the first bad sample in errors.

    Returns:
        `TripteronKinematics` (sample-major views: vectors (3 limbs, N, 3), scalars (3, N)).

    Raises:
        WorkspaceError: unreachable or singular pose (first bad sample's time and limb).
    """
    k = ik_internal(params, r, rd, rdd, t)
    fields = TripteronKinematics.__dataclass_fields__
    return TripteronKinematics(**{
        name: (np.moveaxis(k[name], 0, -1) if k[name].ndim == 3 else k[name]) for name in fields
    })
