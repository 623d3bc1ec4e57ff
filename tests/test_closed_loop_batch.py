"""The batched core `tripteron_rps.closed_loop` equals a loop of per-sample reference forms.

The reference (tests/reference/closed_loop_per_sample.py) writes each formula for one sample with
float arithmetic and its own log map and SVD step.

Random frames (seeded): rotations from random rotation vectors, including angles near a half
turn (the log map's hard case) and near zero; Jacobians, accelerations and rates random.
Tolerance TOL = 1e-12 relative: the same formulas evaluated in a different order (Shepperd's
quaternion instead of scipy's), round-off amplified at most by the log map's Jacobian near a
half turn.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference import closed_loop_per_sample as cl
from scipy.spatial.transform import Rotation

from tripteron_rps import closed_loop as cb

TOL = 1e-12
KINDS = ("3d", "6d", "revolute", "universal", "6d")


def _frames(rng, n_samples, nq, angles):
    k = len(KINDS)
    rot = Rotation.from_rotvec(rng.normal(size=(n_samples * k * 2, 3))).as_matrix()
    rot = rot.reshape(n_samples, 2, k, 3, 3)
    axis = rng.normal(size=(n_samples, k, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    rel = Rotation.from_rotvec((axis * angles[:, None, None]).reshape(-1, 3)).as_matrix()
    rot[:, 1] = rot[:, 0] @ rel.reshape(n_samples, k, 3, 3)  # R_B = R_A rel(angle)
    pos = rng.normal(size=(n_samples, 2, k, 3))
    jac = rng.normal(size=(n_samples, 2, k, 6, nq))
    acc = rng.normal(size=(n_samples, 2, k, 6))
    return pos, rot, jac, acc


def _pairs(pos, rot, jac, acc, i):
    return [(cl.Frame(rot[i, 0, c], pos[i, 0, c], jac[i, 0, c], acc[i, 0, c]),
             cl.Frame(rot[i, 1, c], pos[i, 1, c], jac[i, 1, c], acc[i, 1, c]))
            for c in range(len(KINDS))]


def _close(a, b):
    return np.abs(a - b).max() <= TOL * max(1.0, np.abs(b).max())


def test_rows_drift_wrenches_match_the_per_sample_core():
    """Residuals, rows, drifts and loop wrenches, near-zero to near-half-turn rotations."""
    rng = np.random.default_rng(7)
    angles = np.array([0.0, 1e-9, 1e-5, 0.3, 2.0, np.pi - 1e-6, np.pi - 1e-3, 3.0])
    pos, rot, jac, acc = _frames(rng, angles.size, 7, angles)
    qd = rng.normal(size=(angles.size, 7))
    c, j = cb.closure_rows(KINDS, pos[:, 0], rot[:, 0], jac[:, 0], pos[:, 1], rot[:, 1],
                           jac[:, 1])
    dr = cb.closure_drift(KINDS, rot[:, 0], jac[:, 0], acc[:, 0], rot[:, 1], jac[:, 1],
                          acc[:, 1], qd)
    lam = rng.normal(size=c.shape)
    wr = cb.loop_wrenches(KINDS, rot[:, 0], rot[:, 1], lam)
    for i in range(angles.size):
        pairs = _pairs(pos, rot, jac, acc, i)
        rows = [cl.closure_rows(k, fa, fb) for k, (fa, fb) in zip(KINDS, pairs, strict=True)]
        assert _close(c[i], np.concatenate([r[0] for r in rows])), angles[i]
        assert _close(j[i], np.concatenate([r[1] for r in rows])), angles[i]
        want = np.concatenate([cl.closure_drift(k, fa, fb, qd[i])
                               for k, (fa, fb) in zip(KINDS, pairs, strict=True)])
        assert _close(dr[i], want), angles[i]
        start = np.cumsum([0] + [cl.ROWS[k] for k in KINDS])
        want = np.stack([cl.wrench_map(k, fa, fb) @ lam[i, start[n]:start[n + 1]]
                         for n, (k, (fa, fb)) in enumerate(zip(KINDS, pairs, strict=True))])
        assert _close(wr[i], want), angles[i]


def test_rotvec_matches_scipy_at_and_near_a_half_turn():
    """The log map: scipy's rotation vector (or its negative exactly at pi)."""
    rng = np.random.default_rng(3)
    axis = rng.normal(size=(6, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    vec = axis * np.array([0.0, 1e-12, 0.5, np.pi - 1e-9, np.pi - 1e-4, 2.5])[:, None]
    got = cb.rotvec(Rotation.from_rotvec(vec).as_matrix())
    assert np.abs(got - vec).max() <= 1e-9  # conditioning of the matrix near pi: 1e-16/1e-9
    half = cb.rotvec(Rotation.from_rotvec(axis * np.pi).as_matrix())
    assert np.allclose(np.abs(np.einsum("ni,ni->n", half, axis)), np.pi, atol=1e-12)


@pytest.mark.parametrize("redundant", [False, True])
def test_rates_and_forces_match_the_per_sample_core(redundant):
    """Min-norm rates and forces, square and redundant (repeated) rows."""
    rng = np.random.default_rng(11)
    n_samples, nq, n_act = 5, 6, 2
    rows = rng.normal(size=(n_samples, 4, nq))
    if redundant:
        rows = np.concatenate([rows, rows[:, :2]], axis=1)  # rank 4 of 6 rows
    act, free = np.array([0, 3]), np.array([1, 2, 4, 5])
    rate = rng.normal(size=(n_samples, n_act))
    free_rate = rng.normal(size=(n_samples, 4))
    x = np.zeros((n_samples, nq))
    x[:, act], x[:, free] = rate, free_rate
    bias = -np.einsum("nmi,ni->nm", rows, x)  # consistent: x solves J x + bias = 0
    got = cb.rates(rows, act, free, rate, bias=bias)
    selection = np.zeros((nq, n_act))
    selection[act, np.arange(n_act)] = 1.0
    b = rng.normal(size=(n_samples, nq))
    tau, lam, null, cond, rank = cb.solve_forces(selection, rows, b)
    for i in range(n_samples):
        assert _close(got[i], cl.rates(rows[i], act, free, rate[i], bias=bias[i]))
        sol = cl.solve_forces(selection, rows[i], b[i])
        assert _close(tau[i], sol.tau) and _close(lam[i], sol.lam)
        assert rank[i] == sol.rank and abs(cond[i] - sol.cond) <= 1e-9 * sol.cond
        assert null[i].shape == sol.null_lam.shape


def test_inconsistent_forces_name_the_sample():
    """A system [S J^T] x = b without solution raises with the first bad sample's index."""
    selection = np.zeros((3, 1))
    selection[0, 0] = 1.0
    jac = np.zeros((2, 1, 3))
    jac[:, 0, 1] = 1.0
    b = np.array([[1.0, 2.0, 0.0], [1.0, 2.0, 5.0]])  # sample 1 loads an unconstrained dof
    with pytest.raises(cl.ClosedLoopError) as err:
        cb.solve_forces(selection, jac, b)
    assert err.value.args[1] == 1


def test_batched_newton_matches_the_per_sample_newton():
    """Newton on a set of nonlinear systems, from the same starts, reaches the same roots."""
    rng = np.random.default_rng(5)
    a = rng.normal(size=(4, 3, 3)) + 3 * np.eye(3)
    target = rng.normal(size=(4, 3))

    def evaluate_one(i):
        return lambda q: (a[i] @ np.sin(q) - target[i] * 0.3,
                          a[i] * np.cos(q)[None, :])

    def evaluate(q, which):  # only the problems still moving are evaluated
        return (np.einsum("nij,nj->ni", a[which], np.sin(q)) - target[which] * 0.3,
                a[which] * np.cos(q)[:, None, :])

    q0 = np.zeros((4, 3))
    free = np.arange(3)
    q, err, c, _, _ = cb.newton(evaluate, q0, free, tol=1e-14)
    for i in range(4):
        one = cl.newton(evaluate_one(i), q0[i], free, tol=1e-14)
        assert np.abs(q[i] - one.q).max() <= 1e-12 and err[i] <= 1e-14
        assert np.abs(c[i]).max() == err[i]


def test_extrapolate_is_exact_on_cubics():
    """Four-point Lagrange extrapolation reproduces a cubic in time exactly (to round-off)."""
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    cubic = lambda s: np.stack([1 + s - 2 * s**2 + 3 * s**3, -s**3], axis=-1)  # noqa: E731
    ahead = np.array([0.5, 0.9])
    assert np.abs(cb.extrapolate(t, cubic(t), ahead) - cubic(ahead)).max() <= 1e-12
