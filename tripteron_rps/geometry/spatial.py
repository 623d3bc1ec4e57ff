"""Rotations over a leading sample axis (matrices (..., 3, 3), quaternions (..., 4)).

Quaternions are unit and scalar-first, e = (e0, e1, e2, e3), as in docs/columns.md
(MuJoCo's order; Pinocchio's is (x, y, z, w): convert at the engine boundary). Both
conversions are `scipy.spatial.transform.Rotation`'s; ``R @ x_body`` gives the vector in the
outer frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def quat_to_rot(e):
    """Rotation matrices of unit quaternions (scalar first, either sign), shape (..., 3, 3)."""
    e = np.asarray(e, dtype=float)
    rot = Rotation.from_quat(e.reshape(-1, 4), scalar_first=True).as_matrix()
    return rot.reshape(e.shape[:-1] + (3, 3))


def rot_to_quat(R):
    """Unit quaternions (scalar first, e0 >= 0) of rotation matrices, shape (..., 4).

    Accurate for every rotation, half turns (e0 = 0) included: scipy takes the largest of the
    four squared components as the pivot.
    """
    R = np.asarray(R, dtype=float)
    e = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(canonical=True, scalar_first=True)
    return e.reshape(R.shape[:-2] + (4,))
