"""DeNOC blocks of the fast 3-RPS model, component-first (Decoupled Natural Orthogonal Complement).

Rahmani Hanzaki and Yoosefi, eqs. (1)-(15) (after Saha 1999), corrected where the print is
wrong (docs/errata.md). Arrays are component-first (`tripteron_rps.geometry.soa`: vectors
(3, ..., N), samples last); a twist is the pair (omega [rad/s], v [m/s] of the body point at
the link origin O_i), a wrench the pair (n [N m] about O_i, f [N]), eq. (1). The samples-first
forms with the matrices A, P, M and N (the tests' reference) are in `tests/reference/denoc.py`.
"""

from __future__ import annotations

from ..geometry import soa


def child_twist_cf(w_p, v_p, a, dw, dv):
    """``t_i = A_{i,p} t_p + P_i theta_dot_i`` (eqs. 2-4): ``(omega_i, v_i)``.

    Args:
        w_p, v_p: Parent twist (angular velocity, velocity of O_p), (3, ..., N).
        a: ``r_Op - r_Oi`` [m] (eq. 3), (3, ..., N).
        dw, dv: ``P_i theta_dot_i`` (angular, linear parts), broadcastable.
    """
    return w_p + dw, v_p + soa.cross(a, w_p) + dv


def child_twist_rate_cf(al_p, acc_p, w_p, a, a_dot, dal, dacc):
    """``t_dot_i = A t_dot_p + A_dot t_p + P_i theta_ddot_i + P_dot_i theta_dot_i`` (eq. 4).

    Args:
        al_p, acc_p, w_p: Parent angular acceleration, acceleration of O_p, angular velocity.
        a, a_dot: ``r_Op - r_Oi`` and its rate ``v(O_p) - v(O_i)``.
        dal, dacc: ``P_i theta_ddot_i + P_dot_i theta_dot_i`` (angular, linear parts).
    """
    return al_p + dal, acc_p + soa.cross(a, al_p) + soa.cross(a_dot, w_p) + dacc


def transfer_wrench_cf(n, f, r_from, r_to):
    """``A^T w`` (eq. 24): the wrench (n about r_from, f) about r_to."""
    return n + soa.cross(r_from - r_to, f), f


def newton_euler_cf(mass, d, w, al, acc, inertia_omega, inertia_alpha, g):
    """``w* = M t_dot + W M E t - w^gravity`` about O_i (eqs. 8-9, errata R4): ``(n, f)``.

    With ``M = [[I_O, m skew(d)], [-m skew(d), m 1]]`` (errata R4) this is eq. (8)
    minus the gravity wrench, without forming M, W or E: ``n = I_O alpha + omega x I_O omega
    + d x m (a - g)``, ``f = m (a + alpha x d + omega x (omega x d) - g)``; the caller
    supplies ``I_O omega`` and ``I_O alpha`` (cheap for a rod or a rotated diagonal inertia).

    Args:
        mass: [kg]. d: O_i to the CoM [m], (3, ..., N).
        w, al, acc: Twist and rate parts: omega, alpha, a(O_i).
        inertia_omega, inertia_alpha: ``I_O omega``, ``I_O alpha``.
        g: Gravitational acceleration [m/s^2], (3, 1).
    """
    n = inertia_alpha + soa.cross(w, inertia_omega) + soa.cross(d, mass * (acc - g))
    f = mass * (acc + soa.cross(al, d) + soa.cross(w, soa.cross(w, d)) - g)
    return n, f
