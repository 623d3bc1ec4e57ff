"""RK4 on the half-step grid: the part shared by both engines' forward simulations.

`pinocchio_engine.forward.simulate` and `mujoco_engine.forward.simulate` integrate the
closed-loop forward dynamics under actuator forces given on a fine grid t_0, t_0 + h/2, ...,
t_0 + n h (an odd number of samples): each RK4 step of length h takes its stage forces at t_k
(stage 1), t_k + h/2 (stages 2 and 3) and t_k + h (stage 4), and the simulated positions are
reported on the coarse grid t_0, t_0 + h, ... (`half_step_grid`).

`rkmk4_step` is the classical RK4 tableau in Runge-Kutta-Munthe-Kaas form: the stages
integrate the tangent increment xi from the step's start q (q_stage = integrate(q, xi)), so
that a configuration space with rotations (a free joint's quaternion) keeps fourth order when
the stage rate is xi' = dexp^-1(xi) qd. With xi' = qd (no correction) the same stages are what
`mujoco_engine.forward._rk4_step` computes with ``mj_integratePos``: identical on hinges and slides,
second order in a free joint's rotation.

A windowed replay (`restart_samples`) restarts the simulation from the trajectory's exact
state every few coarse steps: each window then measures the model over a fixed horizon,
independent of the trajectory's length (the mechanisms are open-loop unstable under prescribed
forces, so the drift of one replay over the whole trajectory grows exponentially with it).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tripteron_rps import chunks

T_END_SLACK = 1e-12  # [s] a coarse sample at t_end within this counts as <= t_end
#: Spacing of the engine's continuation to the restart states of a windowed replay [s]: each
#: closed state is the Newton solution started from the previous one this far back (a few mm
#: of motion on the catalogue), never from half a second away, where Newton can reach another
#: assembly of the mechanism.
CONTINUATION_STEP = 0.01


def half_step_grid(t, act, t_end=None):
    """Check the half-step grid of `simulate` and count the coarse samples to simulate.

    Args:
        t: Fine sample times t_0, t_0 + h/2, ... [s], shape (N,), N odd.
        act: Actuator forces on that grid [N], anything of N x 3 elements.
        t_end: Stop at the last coarse sample with t <= t_end [s] (None: the whole grid).

    Returns:
        (t (N,) float [s], act (N, 3) float [N], n_out): the coarse grid is t[::2][:n_out].

    Raises:
        ValueError: an even number of samples (not a half-step grid).
    """
    t = np.asarray(t, dtype=float)
    if t.size % 2 != 1:
        raise ValueError("simulate needs the half-step grid: an odd number of samples")
    act = np.asarray(act, dtype=float).reshape(t.size, 3)
    n_out = (t.size - 1) // 2 + 1
    if t_end is not None:
        n_out = int(np.sum(t[::2] <= t_end + T_END_SLACK))
    return t, act, n_out


def restart_samples(n_out, every=None):
    """Coarse samples where a windowed replay restarts from the exact state.

    Args:
        n_out: Number of coarse samples simulated.
        every: Window length in coarse steps (None: one window over the whole grid).

    Returns:
        Sorted indices 0, every, 2 every, ... below n_out - 1 (always including 0), shape (W,):
        window j runs from sample starts[j] to starts[j + 1] (the last one to n_out - 1).

    Raises:
        ValueError: `every` below 1.
    """
    if every is None:
        return np.zeros(1, dtype=int)
    if every < 1:
        raise ValueError(f"a replay window needs at least one step, got {every}")
    return np.arange(0, max(n_out - 1, 1), int(every))


def replay_span(n_out, every=None, windows=None):
    """The restart samples and the coarse span of windows `windows` of a windowed replay.

    Args:
        n_out: Number of coarse samples of the whole replay.
        every: Window length in coarse steps (None: one window).
        windows: (first, stop): replay windows first..stop-1 only (None: all), so that a long
            replay can be shared among processes.

    Returns:
        (starts, k0, k1): the restart samples of those windows (W,) and the span k0..k1 of
        coarse samples they cover (k0 = starts[0]).
    """
    starts = restart_samples(n_out, every)
    first, stop = (0, starts.size) if windows is None else windows
    if not 0 <= first < stop <= starts.size:
        raise ValueError(f"windows {first}..{stop - 1} outside 0..{starts.size - 1}")
    k1 = int(starts[stop]) if stop < starts.size else n_out - 1
    return starts[first:stop], int(starts[first]), k1


def continuation_samples(t_coarse, coarse):
    """Coarse samples an engine closes, in order, to reach the restart samples `coarse`.

    Args:
        t_coarse: Coarse grid [s], shape (N,).
        coarse: Sorted restart samples (indices into t_coarse), shape (W,).

    Returns:
        (grid, where): the samples to close one after the other, every `CONTINUATION_STEP`
        from 0 and each restart sample, shape (G,); and the position of each restart sample
        in `grid`, shape (W,).
    """
    coarse = np.asarray(coarse, dtype=int)
    h = t_coarse[1] - t_coarse[0] if len(t_coarse) > 1 else 1.0
    stride = max(1, int(round(CONTINUATION_STEP / h)))
    grid = np.union1d(np.arange(0, coarse[-1] + 1, stride), coarse)
    return grid, np.searchsorted(grid, coarse)


def continuation_trajectory(fine, coarse):
    """The samples of `fine` an engine closes to reach the coarse restart samples `coarse`.

    Args:
        fine: Trajectory on the half-step grid (the coarse grid is ``fine.t[::2]``).
        coarse: Sorted restart samples (indices into the coarse grid), shape (W,).

    Returns:
        (some, where): the trajectory of `continuation_samples`' grid, and the position of
        each restart sample in it, shape (W,).
    """
    grid, where = continuation_samples(fine.t[::2], coarse)
    cut = 2 * grid
    some = dataclasses.replace(fine, t=fine.t[cut], q=fine.q[cut], qd=fine.qd[cut],
                               qdd=fine.qdd[cut])
    return some, where


def exact_states(fine, coarse, solve_piece):
    """An engine's closed states at coarse samples `coarse` (sorted indices into fine.t[::2]).

    The engine closes the samples of `continuation_samples` up to the last one asked for, each
    from the previous one (its own continuation: a Newton start half a second away can reach
    another assembly), in chunks carrying the state (`tripteron_rps.chunks`).

    Args:
        fine: Trajectory on the half-step grid.
        coarse: Sorted restart samples (indices into the coarse grid), shape (W,).
        solve_piece: ``solve_piece(chunk, start) -> ((q, qd), end)`` of the engine: the closed
            configurations and consistent velocities of the chunk's samples, and its end state.

    Returns:
        (q (W, nq), qd (W, nv)) at each restart sample.
    """
    some, where = continuation_trajectory(fine, coarse)
    parts = [out for _, out in chunks.run(some, solve_piece)]
    return tuple(np.concatenate([p[k] for p in parts])[where] for k in (0, 1))


def rkmk4_step(rate, integrate, q, v, h, u0, u_half, u1):
    """One classical RK4 step of (q, qd) over h, Runge-Kutta-Munthe-Kaas form.

    Args:
        rate: ``rate(q0, xi, v, u) -> (xi', a)``: at the configuration integrate(q0, xi) with
            velocity v (nv,) and actuator forces u (3,) [N], the rate of the tangent
            increment xi' (nv,) (dexp^-1(xi) v, or v itself on a vector space) and the
            acceleration a (nv,).
        integrate: ``integrate(q0, xi) -> q`` on the configuration manifold.
        q: Configuration at the step's start, shape (nq,).
        v: Velocity, shape (nv,).
        h: Step [s].
        u0, u_half, u1: Actuator forces at t, t + h/2, t + h [N], shape (3,).

    Returns:
        (q (nq,), v (nv,)) at t + h.
    """
    k1x, k1v = rate(q, np.zeros_like(v), v, u0)
    k2x, k2v = rate(q, 0.5 * h * k1x, v + 0.5 * h * k1v, u_half)
    k3x, k3v = rate(q, 0.5 * h * k2x, v + 0.5 * h * k2v, u_half)
    k4x, k4v = rate(q, h * k3x, v + h * k3v, u1)
    xi = h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    return integrate(q, xi), v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
