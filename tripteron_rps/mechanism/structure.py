"""What the closures leave free: rank, mobility, idle directions, suggested locks, assembly.

Works on any engine model that offers the `closed_loop` rows: an object with
``constraints(q) -> (c, J)`` and its batched ``evaluate(q (N, n)) -> (c, J)``, coordinate
index arrays ``act`` and ``free``, ``coord_names``
(joint name per coordinate), ``q_init`` and ``close(q0)`` (Newton; raises on failure), as
`tripteron_rps.engines.pinocchio_engine.generic.PinocchioMechanism` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .. import closed_loop as cl
from ..errors import InputError


def localized(null):
    """The idle directions in a basis where each moves one pivot joint alone.

    Column-pivoted QR of the basis picks k pivot coordinates (the best-conditioned k x k
    block); the basis times that block's inverse is 1 at its own pivot, 0 at the others, so
    each direction names the joints coupled to one pivot (e.g. one rod's two spins).

    Returns:
        (directions (n_p, k), pivots (k,)).
    """
    if null.shape[1] == 0:
        return null, np.zeros(0, dtype=int)
    _, _, piv = scipy.linalg.qr(null.T, pivoting=True)
    piv = piv[:null.shape[1]]
    return null @ np.linalg.inv(null[piv]), piv


def suggest_locks(null, names):
    """Joints whose locking removes the idle directions (the pivots of `localized`).

    Args:
        null: Basis of the idle directions over the passive coordinates, shape (n_p, k).
        names: Joint name of each passive coordinate.

    Returns:
        k joint names: locking them leaves the passive block with full column rank.
    """
    return [names[i] for i in localized(null)[1]]


@dataclass
class Structure:
    """The structure of a mechanism at one assembled configuration.

    Attributes:
        q: The configuration (engine coordinate order).
        rows: Constraint rows (closures and locks).
        rank: Rank of the constraint Jacobian J.
        passive_rank: Rank of its passive block (actuators locked).
        mobility: n - rank (degrees of freedom the closures and locks leave).
        idle: Idle directions: for each, the names of the joints moving along it.
        locks: Suggested joints to lock (one per idle direction).
        measure: `closed_loop.singularity_measure` of the passive block.
        cond: Condition number of [S J^T] (inf when dependent actuators).
        dependent: True when the actuator forces are not unique.
        dependent_actuators: The actuators whose forces the null space of [S J^T] moves
            (empty when unique).
    """

    q: np.ndarray
    rows: int
    rank: int
    passive_rank: int
    mobility: int
    idle: list
    locks: list
    measure: float
    cond: float
    dependent: bool
    dependent_actuators: list


def structure(model, q):
    """Rank, mobility, idle directions and the [S J^T] checks at configuration q."""
    _, jac = model.constraints(q)
    free = model.free
    names = [model.coord_names[i] for i in free]
    jp = jac[:, free]
    null = cl.idle_directions(jp)
    idle = [cl.moving_joints(v, names) for v in localized(null)[0].T]
    rank = int(cl.min_norm(jac[None], np.zeros((1, jac.shape[0])), lu=False).rank[0]) \
        if jac.size else 0
    a = np.concatenate([model.selection, jac.T], axis=1)
    sol = cl.min_norm(a[None], np.zeros((1, a.shape[0])), lu=False)
    a_null, s, a_rank = sol.null[0], sol.s[0], int(sol.rank[0])
    moved = (np.abs(a_null[:len(model.act)]).max(axis=1) > 1e-6 if a_null.size
             else np.zeros(len(model.act), dtype=bool))
    dependent = bool(moved.any())
    act_names = [model.coord_names[i] for i in model.act]
    cond = float(s[0] / s[a_rank - 1]) if a_rank else np.inf
    return Structure(q, jac.shape[0], rank, len(free) - null.shape[1], jac.shape[1] - rank,
                     idle, suggest_locks(null, names), cl.singularity_measure(jp),
                     np.inf if dependent else cond, dependent,
                     [n for n, m in zip(act_names, moved, strict=True) if m])


def require_determined(mech, st):
    """InputError for an unresolved idle direction or dependent actuators."""
    if st.idle:
        parts = [f"idle direction {i + 1} moves {', '.join(j)}" for i, j in enumerate(st.idle)]
        raise InputError(f"{len(st.idle)} idle direction(s) with every actuator locked (the "
                         f"motion is undetermined): {'; '.join(parts)}; add "
                         f"locked_joints: [{', '.join(st.locks)}]", file=mech.yaml_path)
    if st.dependent:
        raise InputError(f"dependent actuators: the forces of "
                         f"{', '.join(st.dependent_actuators)} are not unique (they drive "
                         f"{st.mobility} independent motions with {len(mech.actuated)} "
                         "actuators)", file=mech.yaml_path)


def search_assembly(model, starts=40, spread=0.3, seed=0, free_actuators=True):
    """Assembled configurations from random starts around `q_init` (Newton on every joint).

    Returns:
        List of (q wrapped to (-pi, pi], max |c|) sorted by |q| (the first is the assembled
        pose nearest the URDF zero), duplicates removed.
    """
    rng = np.random.default_rng(seed)
    n = len(model.coord_names)
    free = np.arange(n) if free_actuators else model.free
    q0 = np.repeat(model.q_init[None], starts, axis=0)
    q0[1:][:, free] += rng.normal(0.0, spread, (starts - 1, len(free)))
    r = cl.newton(model.evaluate, q0, free, tol=1e-13, max_iter=200, max_step=0.2)
    found = []
    for q_k, err in zip(r.q, r.residual_max, strict=True):  # all starts in one batch
        if not err <= 1e-12:
            continue
        q = (q_k + np.pi) % (2 * np.pi) - np.pi
        q[model.prismatic] = q_k[model.prismatic]
        if not any(np.allclose(q, p, atol=1e-6) for p, _ in found):
            found.append((q, float(err)))
    return sorted(found, key=lambda f: float(np.linalg.norm(f[0])))
