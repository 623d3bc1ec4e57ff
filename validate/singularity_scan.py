"""Where the models stop agreeing near a singular pose: the data behind ``singular_tol``.

``python -m validate.singularity_scan`` solves, with every model, poses approaching a
singularity of each mechanism, with the singularity threshold switched off (a copy of the
parameter file with ``singular_tol`` = 1e-300 in a temporary folder), and prints per pose the
shared singularity measure (`tripteron_rps.workspace.singularity_measure`), the largest
actuator force and the largest difference of every pair of models over all force and moment
columns, absolute [N, N m] and relative to the table's largest force or moment:

* Tripteron: the x limb 1e-1 .. 1e-12 m short of stretched (|lambda_x| = u + l - eps, the EE
  at rest in y, z and moving along x as eq. (71)), the case of a fully stretched limb;
* 3-RPS: the legs at rest at d = 0.3 + s ((0.25, 0.25, 0.161) - 0.3) m with s eps short of
  the fold s* where the assembly ends (`rps_fold`); each model assembles the pose from home.

docs/singularity.md gives the figures and the threshold chosen from them.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from tripteron_rps import load_params, solve_array, workspace
from tripteron_rps.errors import TripteronRpsError
from tripteron_rps.params import param_file
from tripteron_rps.trajectory import Trajectory

MODELS = ("analytic", "pinocchio", "mujoco")
PAIRS = (("analytic", "pinocchio"), ("analytic", "mujoco"), ("pinocchio", "mujoco"))
EPS = (1e-1, 1e-2, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11,
       1e-12)  # distances from the singularity: [m] (Tripteron), of the path parameter (3-RPS)
N = 8  # samples per trajectory
FOLD_TARGET = np.array([0.25, 0.25, 0.161])  # [m] 3-RPS legs whose straight path ends at a fold


def unchecked_params(mechanism, folder):
    """The parameter file of `mechanism` with ``singular_tol`` = 1e-300, loaded from `folder`."""
    text = param_file(mechanism).read_text()
    head, rest = text.split("singular_tol:", 1)
    value_line = rest.split("\n")[1]
    rest = rest.replace(value_line, "  value: 1.0e-300", 1)
    path = Path(folder) / f"{mechanism}.yaml"
    path.write_text(head + "singular_tol:" + rest)
    return load_params(path)


def tripteron_case(params, eps):
    """Trajectory with the x limb eps [m] short of stretched: lambda_x = (0, Y - 0.09, 0)."""
    t = np.arange(N) * 0.01
    reach = params.upper.length + params.lower.length - eps
    limb = params.limbs[0]
    q = np.tile([0.7, limb.b[1] + limb.c[1] + reach, limb.b[2] + limb.c[2]], (N, 1))
    qd, qdd = np.zeros_like(q), np.zeros_like(q)
    q[:, 0] = 0.7 + 0.1 * np.sin(4 * t)
    qd[:, 0], qdd[:, 0] = 0.4 * np.cos(4 * t), -1.6 * np.sin(4 * t)
    return Trajectory.from_arrays("tripteron", t, q, qd, qdd)


def rps_legs(s):
    """Leg lengths on the straight path from home towards `FOLD_TARGET` [m], shape (..., 3)."""
    return 0.3 + np.asarray(s)[..., None] * (FOLD_TARGET - 0.3)


def _rps_measure(params, s):
    """The 3-RPS measure at path parameter s, the legs moved there from home in 200 samples."""
    t = np.linspace(0.0, 1.0, 200)
    d = rps_legs(np.linspace(0.0, s, 200))
    traj = Trajectory.from_arrays("rps", t, d, np.gradient(d, t, axis=0), 0 * d)
    return float(workspace.singularity_measure(params, traj)[-1])


def rps_fold(params):
    """Path parameter s* of the fold, where the measure reaches 0 [-].

    Bisection on [0.5, 1] for the last pose the analytical solver assembles, then the measure
    extrapolated to 0 as measure^2 ~ k (s* - s) (a fold: the pose moves as sqrt(s* - s)).
    """
    lo, hi = 0.5, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        try:
            _rps_measure(params, mid)
            lo = mid
        except TripteronRpsError:
            hi = mid
    s1, s2 = lo - 1e-5, lo - 2e-5
    m1, m2 = _rps_measure(params, s1) ** 2, _rps_measure(params, s2) ** 2
    return s1 + m1 * (s1 - s2) / (m2 - m1)


def rps_case(s_fold, eps):
    """Trajectory at rest eps short of the fold s* (each model assembles it from home)."""
    d = np.tile(rps_legs(s_fold - eps), (N, 1))
    return Trajectory.from_arrays("rps", np.arange(N) * 0.01, d, 0 * d, 0 * d)


def row(params, traj):
    """(smallest measure, max |act|, {pair: (abs, rel)}) over the trajectory's samples."""
    measure = workspace.singularity_measure(params, traj)
    tables = {m: solve_array(params, traj, model=m) for m in MODELS}
    first = 4 if params.mechanism == "tripteron" else 11  # the act_* column
    scale = np.abs(tables["analytic"][:, first:]).max()
    diffs = {}
    for a, b in PAIRS:
        d = float(np.abs(tables[a][:, first:] - tables[b][:, first:]).max())
        diffs[(a, b)] = (d, d / scale)
    return float(measure.min()), float(np.abs(tables["analytic"][:, first:first + 3]).max()), diffs


def main(out=sys.stdout):
    """Print the two tables (Markdown)."""
    pairs = " | ".join(f"{a[0]}-{b[0]} abs [N], rel" for a, b in PAIRS)
    with tempfile.TemporaryDirectory() as folder:
        for mech in ("tripteron", "rps"):
            params = unchecked_params(mech, folder)
            s_fold = rps_fold(params) if mech == "rps" else None
            print(f"\n{mech}" + ("" if s_fold is None else f" (fold at s* = {s_fold:.15g}, "
                                                            f"legs {rps_legs(s_fold)} m)"),
                  file=out)
            short = "u + l - abs(lambda_x) [m]" if s_fold is None else "s* - s [-]"
            print(f"| {short} | measure | max abs act [N] | {pairs} |", file=out)
            print("|" + " --- |" * (3 + len(PAIRS)), file=out)
            for eps in EPS:
                traj = tripteron_case(params, eps) if s_fold is None else rps_case(s_fold, eps)
                try:
                    measure, act, diffs = row(params, traj)
                except TripteronRpsError as exc:
                    print(f"| {eps:.0e} | {exc} |", file=out)
                    continue
                cells = " | ".join(f"{d:.1e}, {r:.1e}" for d, r in diffs.values())
                print(f"| {eps:.0e} | {measure:.2e} | {act:.3g} | {cells} |", file=out)


if __name__ == "__main__":
    main()
