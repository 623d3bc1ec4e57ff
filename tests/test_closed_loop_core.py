"""The engine-independent closed-loop core: closure rows, drift, minimum-norm solves.

The core is batched over samples; these tests call it on a batch of 1 (`_rows`, `_drift`).

Frames move along a one-parameter path s: R(s) = exp(s [w]) R0, p(s) = p0 + s v, so the frame
Jacobian (one coordinate) is [v; w] and the classical acceleration at qdd = 0 is zero. Rows
are checked against central differences of the residual (step 1e-6: error ~1e-12 from
truncation, ~1e-10 from round-off, hence 1e-8).
"""

from typing import NamedTuple

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tripteron_rps import closed_loop as cl


class Frame(NamedTuple):
    """One closure frame at one sample: axes (3, 3), origin (3,), rows (6, n), acc (6,)."""

    rot: np.ndarray
    pos: np.ndarray
    jac: np.ndarray
    acc: np.ndarray = np.zeros(6)


def _stack(f):  # one sample, one closure
    return f.pos[None, None], f.rot[None, None], f.jac[None, None], f.acc[None, None]


def _rows(kind, fa, fb):
    (pa, ra, ja, _), (pb, rb, jb, _) = _stack(fa), _stack(fb)
    c, j = cl.closure_rows([kind], pa, ra, ja, pb, rb, jb)
    return c[0], j[0]


def _drift(kind, fa, fb, qd):
    (_, ra, ja, aa), (_, rb, jb, ab) = _stack(fa), _stack(fb)
    return cl.closure_drift([kind], ra, ja, aa, rb, jb, ab, qd[None])[0]


def _frame(r0, p0, w, v, s):
    rot = Rotation.from_rotvec(s * np.asarray(w)).as_matrix() @ r0
    return Frame(rot, np.asarray(p0) + s * np.asarray(v), np.concatenate([v, w])[:, None])


def _path(kind, rng):
    r_a = Rotation.random(random_state=rng).as_matrix()
    rel = {"6d": np.eye(3), "3d": Rotation.random(random_state=rng).as_matrix(),
           "revolute": Rotation.from_rotvec([0, 0, 0.7]).as_matrix(),
           "universal": Rotation.from_euler("XY", [0.4, -0.3]).as_matrix()}[kind]
    p = rng.normal(size=3)
    wa, wb, va, vb = rng.normal(size=(4, 3))
    return (lambda s: _frame(r_a, p, wa, va, s)), (lambda s: _frame(r_a @ rel, p, wb, vb, s))


@pytest.mark.parametrize("kind", ["3d", "6d", "revolute", "universal"])
def test_rows_are_the_residual_derivative_and_drift_the_rows_derivative(kind):
    rng = np.random.default_rng(3)
    fa, fb = _path(kind, rng)
    c0, jac = _rows(kind, fa(0.0), fb(0.0))
    assert np.abs(c0).max() < 1e-15  # the path starts closed
    h = 1e-6
    dc = (_rows(kind, fa(h), fb(h))[0] - _rows(kind, fa(-h), fb(-h))[0])
    assert np.allclose(dc / (2 * h), jac[:, 0], atol=1e-8)
    def rows(s):  # the velocity rows (6d: V_B - V_A, its exact Jacobian where closed)
        a, b = fa(s), fb(s)
        return b.jac - a.jac if kind == "6d" else _rows(kind, a, b)[1]
    djac = rows(h) - rows(-h)
    drift = _drift(kind, fa(0.0), fb(0.0), np.ones(1))
    assert np.allclose(djac[:, 0] / (2 * h), drift, atol=1e-8)


def test_weld_rows_are_exact_away_from_closure():
    """6d: J = d c / d q also at an open pose (log-map Jacobian), where Newton starts."""
    rng = np.random.default_rng(4)
    fa, fb = _path("6d", rng)
    s, h = 0.8, 1e-6
    _, jac = _rows("6d", fa(s), fb(s))
    dc = _rows("6d", fa(s + h), fb(s + h))[0] - _rows("6d", fa(s - h),
                                                                          fb(s - h))[0]
    assert np.allclose(dc / (2 * h), jac[:, 0], atol=1e-8)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_weld_half_turn_flip_is_not_closed(axis):
    """The dot products y_A.z_B, z_A.x_B, x_A.y_B vanish at a half turn; the log map does not."""
    flip = np.diag(np.where(np.arange(3) == axis, 1.0, -1.0))  # half turn about the axis
    fa = Frame(np.eye(3), np.zeros(3), np.zeros((6, 1)))
    fb = Frame(flip, np.zeros(3), np.zeros((6, 1)))
    assert flip[1, 2] == flip[2, 0] == flip[0, 1] == 0.0  # the old residual would be zero
    c, _ = _rows("6d", fa, fb)
    assert np.linalg.norm(c[3:]) == pytest.approx(np.pi, rel=1e-12)


def test_revolute_flipped_axis_is_not_closed():
    fa = Frame(np.eye(3), np.zeros(3), np.zeros((6, 1)))
    fb = Frame(np.diag([1.0, -1.0, -1.0]), np.zeros(3), np.zeros((6, 1)))
    c, _ = _rows("revolute", fa, fb)
    assert np.linalg.norm(c[3:]) == pytest.approx(np.pi, rel=1e-12)


def test_rotvec_inverts_exp_up_to_the_half_turn():
    rng = np.random.default_rng(5)
    for angle in [0.0, 1e-9, 0.3, 3.0, np.pi - 1e-7, np.pi]:
        r = rng.normal(size=3)
        r *= angle / np.linalg.norm(r)
        rot = Rotation.from_rotvec(r).as_matrix()
        back = Rotation.from_rotvec(cl.rotvec(rot[None])[0]).as_matrix()
        assert np.abs(back - rot).max() < 1e-14


def test_solve_forces_gates():
    """Redundant consistent rows are legal; an inconsistent system and dependent actuators
    are errors, never a silent least-squares answer."""
    sel = np.array([[1.0], [0.0]])
    jac = np.array([[0.0, 1.0], [0.0, 2.0]])  # two rows on the same coordinate: redundant
    tau, lam, null_lam, _, _ = cl.solve_forces(sel, jac[None], np.array([[3.0, 4.0]]))
    assert tau[0] == pytest.approx([3.0]) and null_lam[0].shape == (2, 1)
    assert np.allclose(jac.T @ lam[0], [0.0, 4.0], atol=1e-14)
    with pytest.raises(cl.ClosedLoopError, match="no solution"):
        cl.solve_forces(sel, np.array([[[0.0, 0.0]]]), np.array([[0.0, 1.0]]))
    with pytest.raises(cl.ClosedLoopError, match="not unique"):
        cl.solve_forces(np.array([[1.0, 1.0], [0.0, 0.0]]), np.array([[[0.0, 1.0]]]),
                        np.array([[1.0, 1.0]]))


def test_newton_with_redundant_rows_and_idle_directions():
    """Minimum-norm Newton closes redundant rows; the idle direction is found and named."""
    def evaluate(q, _which):  # q2 = q1^2 twice (redundant), q3 free (idle); a batch of 1
        q = q[0]
        c = np.array([q[1] - q[0] ** 2, 2 * (q[1] - q[0] ** 2)])
        return c[None], np.array([[[-2 * q[0], 1.0, 0.0], [-4 * q[0], 2.0, 0.0]]])
    res = cl.newton(evaluate, np.array([[0.5, 0.0, 0.0]]), np.array([1, 2]))
    assert res.residual_max[0] <= 1e-12 and res.q[0, 1] == pytest.approx(0.25)
    null = cl.idle_directions(res.jac[0][:, [1, 2]])
    assert cl.moving_joints(null[:, 0], ["q2", "q3"]) == ["q3"]


def test_lu_fast_path_equals_the_minimum_norm_path():
    """A square, regular passive block: the LU rates and forces equal the SVD ones
    (round-off: cond ~10 times 1e-16); a singular block is refused, not solved."""
    rng = np.random.default_rng(3)
    n, act = 5, np.array([0, 3])
    free = np.array([1, 2, 4])
    jac = rng.normal(size=(1, 3, n))
    sel = np.zeros((n, 2))
    sel[act, [0, 1]] = 1.0
    qd_a, bias, b = rng.normal(size=(1, 2)), rng.normal(size=(1, 3)), rng.normal(size=(1, n))
    np.testing.assert_allclose(cl.rates(jac, act, free, qd_a, bias=bias, full_rank=True),
                               cl.rates(jac, act, free, qd_a, bias=bias, lu=False),
                               atol=1e-13)
    fast, slow = cl.solve_forces(sel, jac, b, free=free), cl.solve_forces(sel, jac, b)
    np.testing.assert_allclose(fast[0], slow[0], atol=1e-13)
    np.testing.assert_allclose(fast[1], slow[1], atol=1e-13)
    singular = jac.copy()
    singular[:, :, free] = 0.0
    with pytest.raises(cl.ClosedLoopError, match="not determined"):
        cl.rates(singular, act, free, qd_a)


def test_batched_singularity_measure_names_the_first_singular_sample():
    """The batched measure equals the per-block one; the fast path's check after the loop
    reports the first block below SINGULAR_RTOL (a non-finite later block does not mask it)."""
    from tripteron_rps.engines import generic
    from tripteron_rps.errors import WorkspaceError

    rng = np.random.default_rng(4)
    blocks = rng.normal(size=(6, 4, 4))
    np.testing.assert_allclose(cl.singularity_measure(blocks),
                               [cl.singularity_measure(b) for b in blocks], rtol=1e-14)
    blocks[2, :, 0] = blocks[2, :, 1]  # two equal columns: singular
    blocks[4] = np.nan
    with pytest.raises(WorkspaceError) as err:
        generic._require_regular_along(blocks, np.arange(6) * 0.1)
    assert err.value.t == pytest.approx(0.2) and "singular pose" in str(err.value)
    generic._require_regular_along(blocks[:2], np.arange(2) * 0.1)  # regular: no error
