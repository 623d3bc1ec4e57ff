"""A trajectory solved chunk by chunk equals the whole-trajectory solve (`tripteron_rps.chunks`).

The continuation is carried across chunk borders (the last closed configuration of a chunk
starts the next), so the Tripteron's elbow branch and the 3-RPS's assembly branch are those of
the whole trajectory; only the warm start of a chunk's first sample differs (one sample back
instead of a cubic extrapolation), which Newton absorbs to its 1e-14 tolerance. Tolerance:
1e-9 N / N m / m (the `roundoff` tier's max abs, gates.toml), far above the ~1e-12 that the
closure tolerance times the force scale allows, far below any branch change (0.1-1 rad
apart, forces changing by newtons).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tripteron_rps import chunks, load_params, load_trajectory
from tripteron_rps.api import solve_array, solve_chunks
from tripteron_rps.columns import COLUMNS
from tripteron_rps.engines.mujoco_engine import forward as mujoco_forward
from tripteron_rps.engines.mujoco_engine import inverse as mujoco
from tripteron_rps.engines.pinocchio_engine import forward as pinocchio_forward
from tripteron_rps.engines.pinocchio_engine import inverse as pinocchio

TRAJ = Path(__file__).resolve().parents[1] / "validate" / "trajectories"
ROUNDOFF = 1e-9  # [N, N m, m] the roundoff tier's max abs
SIZE = 377  # samples per chunk: borders in the middle of the motion, not at a round time


def _whole(params, traj, model, variant):
    if model == "pinocchio":
        return pinocchio.solve_detailed(params, traj, variant).table
    return mujoco.solve_with_report(params, traj, variant)[0]


def _short(name, n=1200):
    traj = load_trajectory(TRAJ / name)
    return chunks.piece(traj, 0, min(n, len(traj)))


CASES = [("tripteron_paper_eq71.toml", "modified"), ("tripteron_paper_eq71.toml", "original"),
         ("rps_smooth.toml", "modified"), ("rps_quintic.toml", "modified")]


@pytest.mark.parametrize("model", ["pinocchio", "mujoco"])
@pytest.mark.parametrize(("name", "variant"), CASES)
def test_chunked_solve_equals_whole(name, variant, model):
    traj = _short(name)
    params = load_params(traj.mechanism)
    whole = _whole(params, traj, model, variant)
    parts = list(solve_chunks(params, traj, model, variant, size=SIZE))
    assert [r.start for r, _ in parts] == list(range(0, len(traj), SIZE))
    chunked = np.concatenate([out for _, out in parts])
    assert chunked.shape == whole.shape
    np.testing.assert_allclose(chunked, whole, rtol=0, atol=ROUNDOFF)


@pytest.mark.parametrize("model", ["pinocchio", "mujoco"])
def test_chunked_forward_equals_whole(model):
    """The forward-dynamics check's chunks carry the engine state the same way [m/s^2]."""
    traj = _short("rps_smooth.toml", 900)
    params = load_params("rps")
    cols = [COLUMNS["rps"].index(c) for c in ("act_1", "act_2", "act_3")]
    act = solve_array(params, traj)[:, cols]
    module = {"pinocchio": pinocchio_forward, "mujoco": mujoco_forward}[model]
    whole = module.forward_accelerations(params, traj, act)
    chunked = np.concatenate([out for _, out in chunks.run(
        traj, lambda p, start, a: module.forward_chunk(params, p, a, start=start), SIZE,
        extra=(act,))])
    np.testing.assert_allclose(chunked, whole, rtol=0, atol=ROUNDOFF)


def test_spans_cover_every_sample_once():
    for n, size in [(0, 5), (1, 5), (5, 5), (6, 5), (2001, 2000)]:
        s = chunks.spans(n, size)
        covered = np.concatenate([np.arange(a, b) for a, b in s])
        assert covered.tolist() == list(range(n))
        assert all(0 < b - a <= size for a, b in s) or n == 0


FOLDER_CASES = ["cassie_like_sines.toml", "robot_delta_sines.toml", "folder_rps_smooth.toml",
                "fourbar_planar_swing.toml"]


@pytest.mark.parametrize("model", ["pinocchio", "mujoco"])
@pytest.mark.parametrize("name", FOLDER_CASES)
def test_chunked_mechanism_folder_equals_whole(name, model):
    """The generic engines carry their continuation the same way (`registry.solve_mechanism`):
    every column within the folders' relative gate, 1e-10 x max(1, max|x|) per column
    (validate/generic.py), with chunk borders at samples 67, 134 (mid-motion); redundant
    closure rows (robot_delta) included, whose min-norm loop columns are unique too."""
    from tripteron_rps.engines.registry import solve_mechanism
    from tripteron_rps.mechanism import load_mechanism
    from tripteron_rps.mechanism.motion import load_motion
    from tripteron_rps.trajectory import peek_mechanism

    path = TRAJ / name
    mech = load_mechanism(peek_mechanism(path), relative_to=path.parent)
    traj = load_motion(path, mech)
    whole = solve_mechanism(mech, traj, model, size=len(traj)).to_numpy()
    chunked = solve_mechanism(mech, traj, model, size=67).to_numpy()
    scale = np.maximum(1.0, np.abs(whole).max(axis=0))
    assert np.all(np.abs(chunked - whole) <= 1e-10 * scale)
