"""Independent check of the Tripteron model: the whole mechanism's Newton-Euler equations as
one linear system per sample, solved numerically, against the closed forms of `tripteron.solve`.

Unknowns (60): per limb, the rail's force on the slider (act_i along e_i plus 2 normal
components) and its moment (3), the slider -> upper and upper -> lower forces (3 + 3) and
moments normal to e_i (2 + 2), the lower-link -> EE force (3) and the EE-joint moments the joint
can carry (x universal: along i x j = k; y spherical: none; z revolute about k: 2 normal to k).
Equations (60): Newton and Euler (about the CoM) of the 9 link/slider bodies and the EE, with the
full inertia tensors (principal axes link, rail, normal) and gyroscopic terms. The matrix has
full rank 60 (the modified mechanism is determinate: mobility 3, three actuators), so the
solution is unique and must equal the closed forms; tolerance TOL_WRENCH (1e-10 N, N m) on
a system whose condition number is 25-50 on eq. (71) (asserted < 1e3).
"""

from __future__ import annotations

import numpy as np
import pytest
import tripteron_cases as tc

from tripteron_rps.tripteron.dynamics import kinematics, solve


def normal_basis(axis):
    """Two unit vectors normal to `axis`, shape (3, 2)."""
    a = np.eye(3)[np.argmin(np.abs(axis))]
    n1 = np.cross(axis, a)
    n1 /= np.linalg.norm(n1)
    return np.stack([n1, np.cross(axis, n1)], axis=1)


def inertia_rate(link, axis_hat, rail, w, wd):
    """dH/dt about the CoM [N m] with the full inertia tensor: I wd + w x (I w), w = w e."""
    frame = np.stack([axis_hat, rail, np.cross(axis_hat, rail)], axis=1)
    inertia = frame @ np.diag(link.inertia_com) @ frame.T
    return inertia @ (wd * rail) + np.cross(w * rail, inertia @ (w * rail))


def assemble(p, k, n, r, rdd, g):
    """Matrix (60, 60), right side (60,) and unknown layout of sample `n`."""
    g_vec = np.array([0.0, 0.0, -g])
    e_z = p.limbs[2].axis
    joints = {}  # name -> (body_a, body_b, point, force basis (3, a), moment basis (3, b))
    for i, limb in enumerate(p.limbs):
        e, nm = limb.axis, limb.name
        perp = normal_basis(e)
        rail_force = np.column_stack([e, perp])  # first column: act_i
        joints[f"rail_{nm}"] = ("ground", f"s{nm}", k.r1[i, n], rail_force, np.eye(3))
        joints[f"pu_{nm}"] = (f"s{nm}", f"u{nm}", k.r1[i, n], np.eye(3), perp)
        joints[f"ul_{nm}"] = (f"u{nm}", f"l{nm}", k.r2[i, n], np.eye(3), perp)
        m_basis = {"x": np.cross(p.limbs[0].axis, p.limbs[1].axis)[:, None],
                   "y": np.zeros((3, 0)), "z": normal_basis(e_z)}[nm]
        joints[f"le_{nm}"] = (f"l{nm}", "ee", k.q_ee[i, n], np.eye(3), m_basis)
    bodies, rhs = {}, []
    for i, limb in enumerate(p.limbs):
        nm, e = limb.name, limb.axis
        bodies[f"s{nm}"] = k.r1[i, n]
        rhs += [p.slider_mass * (k.pdd[i, n] * e - g_vec), np.zeros(3)]
        bodies[f"u{nm}"] = k.com_u[i, n]
        rhs += [p.upper.mass * (k.a_u[i, n] - g_vec),
                inertia_rate(p.upper, k.u_hat[i, n], e, k.omega_u[i, n], k.alpha_u[i, n])]
        bodies[f"l{nm}"] = k.com_l[i, n]
        rhs += [p.lower.mass * (k.a_l[i, n] - g_vec),
                inertia_rate(p.lower, k.l_hat[i, n], e, k.omega_l[i, n], k.alpha_l[i, n])]
    bodies["ee"] = r[n]
    rhs += [p.ee_mass * (rdd[n] - g_vec), np.zeros(3)]
    row = {b: 6 * j for j, b in enumerate(bodies)}
    layout, cols = {}, 0
    for name, (_, _, _, fb, mb) in joints.items():
        layout[name] = (cols, fb.shape[1], mb.shape[1])
        cols += fb.shape[1] + mb.shape[1]
    mat = np.zeros((6 * len(bodies), cols))
    for name, (a, b, point, fb, mb) in joints.items():
        c0, nf, nmo = layout[name]
        for body, sign in ((a, -1.0), (b, 1.0)):
            if body == "ground":
                continue
            r0, arm = row[body], point - bodies[body]
            mat[r0:r0 + 3, c0:c0 + nf] += sign * fb
            mat[r0 + 3:r0 + 6, c0:c0 + nf] += sign * np.cross(arm, fb.T).T
            mat[r0 + 3:r0 + 6, c0 + nf:c0 + nf + nmo] += sign * mb
    return mat, np.concatenate(rhs), joints, layout


@pytest.mark.parametrize("name", ["eq71", "random5"])
def test_closed_forms_equal_the_assembled_linear_system(name):
    p = tc.params()
    traj = tc.eq71_trajectory() if name == "eq71" else tc.states_trajectory(
        *tc.random_states(5, 200))
    k = kinematics(p, traj.q, traj.qd, traj.qdd)
    out = solve(p, traj)
    act = tc.act(out)
    wr = {f"{j}_{c}": tc.columns(out, f"{j}_{c}") for j in ("pu", "ul", "le") for c in "fm"}
    for n in np.linspace(0, len(traj.t) - 1, 15).astype(int):
        mat, rhs, joints, layout = assemble(p, k, n, traj.q, traj.qdd, p.gravity)
        assert mat.shape == (60, 60) and np.linalg.matrix_rank(mat) == 60, f"{name} sample {n}"
        assert np.linalg.cond(mat) < 1e3, f"{name} sample {n}: cond {np.linalg.cond(mat):.3e}"
        x = np.linalg.solve(mat, rhs)
        for name_j, (_, _, _, fb, mb) in joints.items():
            c0, nf, nmo = layout[name_j]
            force, moment = fb @ x[c0:c0 + nf], mb @ x[c0 + nf:c0 + nf + nmo]
            joint, limb = name_j.split("_")
            i = tc.LIMBS.index(limb)
            if joint == "rail":
                err = abs(x[c0] - act[i, n])
                assert err <= tc.TOL_WRENCH, f"{name} t={traj.t[n]}: act_{limb} off by {err:.3e}"
                continue
            err = max(np.abs(force - wr[f"{joint}_f"][i, n]).max(),
                      np.abs(moment - wr[f"{joint}_m"][i, n]).max())
            assert err <= tc.TOL_WRENCH, f"{name} t={traj.t[n]}: {name_j} off by {err:.3e}"
