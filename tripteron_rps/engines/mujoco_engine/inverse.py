"""MuJoCo engine: closed-loop inverse dynamics of the Tripteron and the 3-RPS.

The model is `mjcf.build` (generated URDF tree + loop closures as equality constraints). Per
sample, in MuJoCo's own coordinates (qpos: hinge/slide values, free joint (x, y, z, qw, qx,
qy, qz); qvel: free joint (world linear velocity, body angular velocity)):

1. Kinematics from the MuJoCo closures: the actuated joints set from the inputs (Tripteron
   p_i = (r - b_i) . e_i, 3-RPS s_k = d_k - L_upper), the passive ones by Newton on the
   equality residuals `efc_pos` with Jacobian `efc_J` (`closed_loop.newton_passive`'s
   iteration, `mujoco_engine.passes.Newton`), warm-started by cubic extrapolation from the previous
   four samples (one Newton step per sample). Sample 0 starts from
   `modelgen.tripteron_assembly` (the yaml's elbow branch) or the 3-RPS home keyframe.
2. Rates: J_c qd = 0 and J_c qdd + Jdot_c qd = 0 with the actuated rates given
   (`actuation.complete_rates`); Jdot_c qd from `mj_jacDot` at the equality sites (`_drift`).
3. Tree inverse dynamics M qdd + h from `mj_fullM` and `qfrc_bias` (gravity included), then
   least squares [S J_c^T][tau; lambda] = M qdd + h (`actuation.solve_actuation`: rank and
   condition). Plain `mj_inverse` is not usable: MuJoCo's inverse of its soft constraint
   model derives each equality force from the constraint-space acceleration mismatch, which is
   zero for a consistent closed-loop motion, so the loop forces come out ~1e-7 N and the
   passive joints are left with the loop's forces (up to 6 N m on eq. (71); tested).
4. Joint wrenches: lambda written into `efc_force` (these are MuJoCo's own equality rows, so
   J_c^T lambda = qfrc_constraint), qacc = qdd, `mj_rnePostConstraint`. `cfrc_int[b]` is the
   wrench that b's parent exerts on b, [moment; force] in world axes about the subtree CoM of
   b's root body (`subtree_com[body_rootid[b]]`); it is moved to the joint-centre site. A
   connect's multiplier is the force of A on B at the ball (mjcf.py). All wrenches then follow
   docs/columns.md (first-named body on the second, world axes, about the centre).

`--variant original` (three revolute EE joints): J_c has 12 rows of rank 9 and the solution
is unique up to three self-stress states. `solve_actuation`'s null space carries no actuator
force and no joint force (tested); the table gives the moments minimising the sum of squared
moment norms over the nine joints (`closed_loop.min_norm_moments`).

The per-sample loops are `mujoco_engine.passes` (three passes calling only the MuJoCo stages each
reads; everything between them batched over the samples). Forward dynamics
(`forward_accelerations`, `simulate`, for the harness) are in `mujoco_engine.forward`. Cost on this
2-core machine (1000 samples, best of 9 runs): about 45 us per sample (modified Tripteron),
50 us (3-RPS) and 65 us (original Tripteron: three more `mj_rnePostConstraint` per sample for
the self-stress states, and a full SVD in `solve_actuation`); about half is the four to six
MuJoCo evaluations per sample, the rest Python call overhead and the batched SVD.
"""

from __future__ import annotations

import pickle

import mujoco
import numpy as np

from tripteron_rps import workspace
from tripteron_rps.columns import COLUMNS
from tripteron_rps.engines import actuation, modelgen
from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines.mujoco_engine import build as mjcf
from tripteron_rps.engines.mujoco_engine import passes
from tripteron_rps.errors import WorkspaceError

_CONNECT, _WELD = int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD)
#: Newton tolerances on max |closure residual| [m; weld rotation rows 0.5 sin(angle / 2)].
TOL_CLOSE, TOL_CLOSE_FALLBACK = 4e-15, 1e-12
#: Largest condition number of [S J_c^T] accepted [-]: beyond it round-off (1e-16) could reach
#: 1e-4 of a force. A guard: the shared singularity measure refuses such poses before.
COND_MAX = 1e12


class Engine:
    """A compiled mechanism with the index arrays of `solve` (one per params and variant).

    Args:
        params: TripteronParams or RpsParams.
        variant: ``"modified"`` / ``"original"`` (Tripteron).
    """

    def __init__(self, params, variant="modified"):
        self.params = params
        self.built = mjcf.build(params, variant)
        self.m = m = self.built.spec.compile()
        self.d = mujoco.MjData(m)
        self.act = np.array([m.jnt_dofadr[m.joint(n).id] for n in self.built.actuated])
        self.act_q = np.array([m.jnt_qposadr[m.joint(n).id] for n in self.built.actuated])
        self.passive = np.setdiff1d(np.arange(m.nv), self.act)
        self.selection = np.zeros((m.nv, self.act.size))
        self.selection[self.act, np.arange(self.act.size)] = 1.0
        self._equalities(m)
        src = self.built.wrenches
        self.tree = [i for i, w in enumerate(src) if w.kind == "body"]
        self.tree_body = np.array([m.body(src[i].body).id for i in self.tree])
        self.tree_root = m.body_rootid[self.tree_body]
        self.cut = [i for i, w in enumerate(src) if w.kind == "connect"]
        self.cut_rows = [self.rows[m.equality(src[i].equality).id] for i in self.cut]
        self.centre = np.array([m.site(w.site).id for w in src])
        self.pose_site = m.site(self.built.pose_site).id
        self.pose_body = m.site_bodyid[self.pose_site]
        self._jdot = np.zeros((m.neq, 4, 3, m.nv))  # jacp1, jacr1, jacp2, jacr2
        self._mass = np.zeros((m.nv, m.nv))
        self.newton = passes.Newton(self, (TOL_CLOSE, TOL_CLOSE_FALLBACK))

    def _equalities(self, m):
        """Row offset, type, sites and bodies of every equality (efc order = definition)."""
        self.rows, self.eqs, k = {}, [], 0
        for i in range(m.neq):
            size = {_CONNECT: 3, _WELD: 6}[int(m.eq_type[i])]
            s1, s2 = int(m.eq_obj1id[i]), int(m.eq_obj2id[i])
            self.rows[i] = slice(k, k + size)
            self.eqs.append((int(m.eq_type[i]), s1, s2, int(m.site_bodyid[s1]),
                             int(m.site_bodyid[s2]), float(m.eq_data[i, 10]), k))
            k += size
        self.n_rows = k
        self._pos_rows = np.concatenate([np.arange(e[6], e[6] + 3) for e in self.eqs])
        self._weld = np.array([j for j, e in enumerate(self.eqs) if e[0] == _WELD], dtype=int)
        self._rot_rows = np.array([r for j in self._weld for r in range(self.eqs[j][6] + 3,
                                                                        self.eqs[j][6] + 6)],
                                  dtype=int)
        self._weld_site2 = np.array([self.eqs[j][2] for j in self._weld], dtype=int)
        self._weld_scale = np.array([[0.5 * self.eqs[j][5]] for j in self._weld])
        base = 12 * np.arange(len(self.eqs))[:, None]
        self._p1, self._p2 = (base + np.arange(3)).ravel(), (base + 6 + np.arange(3)).ravel()
        self._r1 = (12 * self._weld[:, None] + 3 + np.arange(3)).ravel()
        self._r2 = (12 * self._weld[:, None] + 9 + np.arange(3)).ravel()

    # -- kinematics ------------------------------------------------------------------------
    def evaluate(self, q):
        """Equality residual (n_rows,) and Jacobian (n_rows, nv) at qpos `q`."""
        res, jac = mjcf.equality_rows(self.m, self.d, q)
        if res.size != self.n_rows:
            raise RuntimeError(f"{res.size} equality rows, expected {self.n_rows}")
        return res, jac

    def integrate(self, q, dv):
        """Configuration moved by the velocity-space step dv (quaternions on their manifold)."""
        q = q.copy()
        mujoco.mj_integratePos(self.m, q, dv, 1.0)
        return q

    def close(self, q, t=None):
        """Newton solve of the closures for the passive coordinates (actuated ones as in q).

        Tolerance `TOL_CLOSE` on max |efc_pos| (a few ulp of the 1 m coordinates, so the
        wrenches are exact to ~1e-13 N); should round-off keep a pose above it, the solve is
        repeated to `TOL_CLOSE_FALLBACK` (the engines' bound).
        """
        for tol in (TOL_CLOSE, TOL_CLOSE_FALLBACK):
            try:
                return cl.newton_passive(self.evaluate, q, self.passive,
                                         integrate=self.integrate, tol=tol, max_iter=30)
            except cl.ClosureError as exc:
                error = exc
        raise WorkspaceError(f"MuJoCo loop closure failed: {error}", t=t) from None

    def _drift(self, qd):
        """Jdot_c qd of the equality rows at a closed configuration, shape (n_rows,).

        connect: (Jdot_1 - Jdot_2) qd at the two sites. weld: the same for the position rows;
        the rotational rows of `efc_J` are 0.5 ts Im(conj(q_2) (0, Jr_1 - Jr_2) q_1) with q_1,
        q_2 the site frames, which is 0.5 ts R_2^T (Jr_1 - Jr_2) once the sites coincide
        (q_1 = q_2 to the closure tolerance); with J_rel qd = 0 the drift of these rows is the
        same map applied to (Jrdot_1 - Jrdot_2) qd (`drift_rows`).
        """
        m, d = self.m, self.d
        buf = self._jdot
        for j, (_etype, s1, s2, b1, b2, _ts, _k) in enumerate(self.eqs):
            mujoco.mj_jacDot(m, d, buf[j, 0], buf[j, 1], d.site_xpos[s1], b1)
            mujoco.mj_jacDot(m, d, buf[j, 2], buf[j, 3], d.site_xpos[s2], b2)
        acc = buf.reshape(-1, m.nv) @ qd  # per equality: jacp1, jacr1, jacp2, jacr2 rows
        rot = d.site_xmat[self._weld_site2].reshape(1, -1, 3, 3)
        return self.drift_rows(acc[None], rot)[0]

    def drift_rows(self, acc, weld_rot):
        """`_drift`'s rows from the site accelerations Jdot qd, batched over N samples.

        Args:
            acc: (N, n_eq * 12): per equality [jacp1, jacr1, jacp2, jacr2] @ qd.
            weld_rot: site-2 frames of the welds, shape (N, n_weld, 3, 3).

        Returns:
            shape (N, n_rows).
        """
        out = np.zeros((acc.shape[0], self.n_rows))
        out[:, self._pos_rows] = acc[:, self._p1] - acc[:, self._p2]
        if self._weld.size:
            rel = (acc[:, self._r1] - acc[:, self._r2]).reshape(acc.shape[0], -1, 1, 3)
            rows = self._weld_scale * np.matmul(rel, weld_rot)[:, :, 0]
            out[:, self._rot_rows] = rows.reshape(acc.shape[0], -1)
        return out

    # -- dynamics ------------------------------------------------------------------------
    def assemble(self, cfrc, com, centre, lam):
        """Joint wrenches [fx, fy, fz, mx, my, mz] about the centres, shape (N, n_joints, 6).

        Args:
            cfrc: (N, n_tree, 6) `cfrc_int` rows; com: (N, n_tree, 3) their reference points;
            centre: (N, n_joints, 3) joint centres [m]; lam: (N, n_rows) multipliers.
        """
        n = cfrc.shape[0]
        out = np.zeros((n, len(self.built.wrenches), 6))
        out[:, self.tree, :3] = cfrc[..., 3:]
        out[:, self.tree, 3:] = actuation.shift_moment(cfrc[..., 3:], cfrc[..., :3], com,
                                                centre[:, self.tree])
        for i, rows in zip(self.cut, self.cut_rows, strict=True):
            out[:, i, :3] = lam[:, rows]  # connect: the force of A on B at the ball, no moment
        return out

    # -- trajectory ------------------------------------------------------------------------
    def inputs(self, traj):
        """Actuated coordinates and rates from the trajectory inputs, each shape (N, 3)."""
        p = self.params
        if p.mechanism == "tripteron":
            axes = np.array([limb.axis for limb in p.limbs])
            base = np.array([limb.b @ limb.axis for limb in p.limbs])
            return traj.q @ axes.T - base, traj.qd @ axes.T, traj.qdd @ axes.T
        return traj.q - p.upper.length, traj.qd, traj.qdd

    def start(self, traj, a0, q0=None):
        """Closed configuration at sample 0 (module docstring, step 1).

        `q0`: None, or a closed qpos near sample 0 (the previous chunk's last, in
        `tripteron_rps.chunks`): Newton continues from it, on the trajectory's branch.
        """
        p, m = self.params, self.m
        t0 = float(traj.t[0])
        if q0 is not None:
            q = np.array(q0, dtype=float)
            q[self.act_q] = a0
            return self.close(q, t0)
        if p.mechanism == "tripteron":
            q = self.built.home_qpos.copy()
            coords = modelgen.tripteron_assembly(p, traj.q[0], self.built.variant, t=t0)
            for name, value in coords.items():
                q[m.jnt_qposadr[m.joint(name).id]] = value
            q[self.act_q] = a0
            return self.close(self._align_split_hinges(q), t0)
        q = self.built.home_qpos.copy()  # 3-RPS: continuation from the level home pose
        home = q[self.act_q].copy()
        n_steps = int(np.ceil(np.abs(a0 - home).max() / 0.01)) + 1
        for s in np.linspace(0.0, 1.0, n_steps + 1)[1:]:
            q[self.act_q] = home + s * (a0 - home)
            q = self.close(q, t0).q
        return self.close(q, t0)

    def _align_split_hinges(self, q):
        """Set each split hinge so the part's frame turns onto C_B about the common z axis."""
        m, d = self.m, self.d
        for etype, s1, s2, b1, _b2, _ts, _k in self.eqs:
            if etype != _WELD:
                continue
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            rel = d.site_xmat[s1].reshape(3, 3).T @ d.site_xmat[s2].reshape(3, 3)
            jnt = m.body_jntadr[b1]
            q[m.jnt_qposadr[jnt]] += np.arctan2(rel[1, 0], rel[0, 0])
        return q

    def diagnose(self, traj, i):
        """After a failed closure: name the limb when the pose is out of reach (Tripteron).

        `modelgen.tripteron_assembly` raises WorkspaceError with the limb that cannot reach
        r, or whose elbow is singular; for a reachable pose it returns and the caller
        re-raises the closure failure.
        """
        if self.params.mechanism == "tripteron":
            modelgen.tripteron_assembly(self.params, traj.q[i], self.built.variant,
                                        t=float(traj.t[i]))

    def check_inputs(self, traj):
        """The models' shared accept/reject decision (`tripteron_rps.workspace.check`).

        Unreachable or singular samples (the analytical kinematics' measure against
        ``singular_tol``) are refused before MuJoCo solves its own closures.
        """
        workspace.check(self.params, traj)

    def predict(self, qs, ts, i):
        """Start of sample i's Newton solve: the previous closed q extrapolated in time.

        Cubic (Lagrange) through the last four solutions, taken as tangent vectors at
        q_{i-1} (`mj_differentiatePos`) and mapped back (`mj_integratePos`): error O(h^4), so
        one Newton step reaches the 1e-14 tolerance; lower order at the first samples.
        """
        m = self.m
        k = min(i, 4)
        idx = range(i - 1, i - 1 - k, -1)
        step = np.zeros(m.nv)
        x = np.zeros(m.nv)
        for j in idx:
            w = 1.0
            for l in idx:
                if l != j:
                    w *= (ts[i] - ts[l]) / (ts[j] - ts[l])
            if j != i - 1:
                mujoco.mj_differentiatePos(m, x, 1.0, qs[i - 1], qs[j])
                step += w * x
        q = qs[i - 1].copy()
        mujoco.mj_integratePos(m, q, step, 1.0)
        return q

    def closed_states(self, traj, start=None):
        """Closed configurations and velocities of every sample (steps 1-2, positions and rates).

        `start`: None, or the qpos of the sample before the first (`start`'s `q0`).

        Returns:
            dict of arrays over the N samples: ``q`` (N, nq), ``qd`` (N, nv), ``jac``
            (N, n_rows, nv), ``residual`` (max closure residual), ``iterations`` (Newton steps)
            (N,), and the actuated ``inputs`` (a, a', a'') (each (N, 3)).
        """
        self.check_inputs(traj)
        a, ad, add = self.inputs(traj)
        q, jac, residual, iterations = passes.closure_pass(self, traj, a, start)
        return {"q": q, "jac": jac, "residual": residual, "iterations": iterations,
                "qd": actuation.complete_rates(jac, self.act, self.passive, ad),
                "inputs": (a, ad, add)}

    def kinematics(self, traj, start=None):
        """Closed configurations, rates and M qdd + h of every sample (steps 1-3).

        Pass 1 per sample: Newton closure (`predict` start); batched velocity; pass 2 per
        sample: drift Jdot_c qd, M and qfrc_bias; batched acceleration (`mujoco_engine.passes`).

        Returns:
            dict of arrays over the N samples: ``q`` (N, nq), ``qd``, ``qdd``, ``tau_tree``
            (N, nv), ``jac`` (N, n_rows, nv), ``residual`` (max closure residual),
            ``iterations`` (Newton steps) (N,).
        """
        out = self.closed_states(traj, start)
        mass, bias, drift = passes.rate_pass(self, out["q"], out["qd"])
        qdd = out["qdd"] = actuation.complete_rates(out["jac"], self.act, self.passive,
                                             out.pop("inputs")[2], bias=drift)
        out["tau_tree"] = np.einsum("nij,nj->ni", mass, qdd) + bias
        return out

    def run(self, traj, start=None):
        """The section-5 table and a report (rank, cond, closure residual, Newton iterations).

        `start`: None, or the qpos of the sample before the first (`closed_states`).

        Pass 1 and 2 (`kinematics`): closure, rates, M qdd + h; one batched least squares;
        pass 3 per sample: `mj_rnePostConstraint` with the multipliers (`mujoco_engine.passes`);
        wrenches moved to the joint centres.
        """
        kin = self.kinematics(traj, start)
        n = traj.t.size
        tau, lam, report = actuation.solve_actuation(self.selection, kin["jac"], kin["tau_tree"])
        rep = {"residual": kin["residual"], "iterations": kin["iterations"],
               "rank": report.rank, "cond": report.cond, "lsq": report.residual,
               "q": kin["q"], "qd": kin["qd"], "qdd": kin["qdd"]}
        bad = ~(report.cond <= COND_MAX)
        if bad.any():  # a guard only: singular poses are refused by `check_inputs`
            i = int(np.argmax(bad))
            raise WorkspaceError("MuJoCo: [S J_c^T] is numerically singular (condition number "
                                 f"{report.cond[i]:.3g} > {COND_MAX:.0e})", t=float(traj.t[i]))
        null = report.nullspace[:, self.act.size:]  # lambda part of the self-stress states
        cfrc, com, sites, xpos, xquat = passes.wrench_pass(self, kin["q"], kin["qd"],
                                                           kin["qdd"], lam, null)
        centre = sites[:, self.centre]
        wr = self.assemble(cfrc[0], com, centre, lam)
        if null.shape[2]:
            wr = self.min_norm(wr, cfrc, com, centre, lam, null)
        if self.params.mechanism == "tripteron":
            cols = [traj.t[:, None], sites[:, self.pose_site], tau]
        else:
            e = np.where(xquat[:, :1] >= 0, xquat, -xquat)
            cols = [traj.t[:, None], traj.q, xpos, e, tau]
        table = np.concatenate(cols + [wr.reshape(n, -1)], axis=1)
        assert table.shape[1] == len(COLUMNS[self.params.mechanism])
        return table, rep

    def min_norm(self, wr, cfrc, com, centre, lam, null):
        """Wrenches with the minimum sum of squared joint moments (original variant).

        The self-stress state j changes the wrenches by ``assemble(cfrc[j + 1]) - wr``, with no
        actuator force; the combination z minimising |m + B z|^2 (B: the states' moment
        changes) is `closed_loop.min_norm_moments`'s, solved here for all samples at once by
        the normal equations (B has full column rank: each state loads two limbs).
        """
        k = null.shape[2]
        basis = np.stack([self.assemble(cfrc[j + 1], com, centre, lam + null[:, :, j]) - wr
                          for j in range(k)], axis=1)  # (N, k, n_joints, 6)
        b = basis[..., 3:].reshape(wr.shape[0], k, -1)
        rhs = np.einsum("nki,ni->nk", b, wr[..., 3:].reshape(wr.shape[0], -1))
        z = -np.linalg.solve(np.einsum("nki,nli->nkl", b, b), rhs[..., None])[..., 0]
        return wr + np.einsum("nk,nkjc->njc", z, basis)


_CACHE = {}


def engine(params, variant="modified"):
    """The cached `Engine` of a parameter set (gravity included) and variant (built once).

    The model's gravity is the parameter set's (`mjcf.build`); nothing writes into a cached
    engine's model. `engine_for` gives the engine of a trajectory's gravity.
    """
    variant = variant if params.mechanism == "tripteron" else "modified"
    key = pickle.dumps((variant, params))  # exact: repr() would round the floats
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        _CACHE[key] = Engine(params, variant)
    return _CACHE[key]


def engine_for(params, traj, variant="modified"):
    """The cached `Engine` for a trajectory: the parameters under its effective gravity."""
    return engine(params.with_gravity(traj.effective_gravity(params)), variant)


def solve_with_report(params, traj, variant="modified", start=None):
    """`solve` plus a per-sample report.

    `start`: None, or the qpos (nq,) of the sample before ``traj``'s first (the previous
    chunk's last ``q``, `tripteron_rps.chunks`): sample 0 is closed from it, not assembled.

    Returns:
        (table (N, len(COLUMNS)), dict of (N,) arrays: ``rank`` and ``cond`` of [S J_c^T],
        ``lsq`` its least-squares residual [N, N m], ``residual`` max |closure residual|
        [m; weld rotation rows: 0.5 * sin(angle / 2)], ``iterations`` Newton steps; and the
        tree state ``q`` (N, nq), ``qd``, ``qdd`` (N, nv) in MuJoCo's coordinates).
    """
    if traj.mechanism != params.mechanism:
        raise ValueError("parameters and trajectory are for different mechanisms")
    return engine_for(params, traj, variant).run(traj, start)


def report_line(rep):
    """One line on the closed-loop solve from `solve_with_report`'s report."""
    return (f"mujoco: [S J_c^T] rank {int(rep['rank'].min())}..{int(rep['rank'].max())}; "
            f"cond <= {rep['cond'].max():.3g}; least-squares residual <= {rep['lsq'].max():.1e}; "
            f"closure residual <= {rep['residual'].max():.1e}")


def solve(params, traj, variant="modified"):
    """MuJoCo closed-loop inverse dynamics of a trajectory (module docstring).

    Args:
        params: TripteronParams or RpsParams (loaded from a yaml file).
        traj: Trajectory of the same mechanism; gravity = traj.gravity if set, else
            params.gravity [m/s^2].
        variant: Tripteron ``"modified"`` or ``"original"`` (minimum-norm moments); ignored
            for the 3-RPS.

    Returns:
        Array (N, len(COLUMNS[mechanism])) in the column order of docs/columns.md.
        The pose columns are the engine's (Tripteron: EE reference point r; 3-RPS: platform
        centroid and quaternion, scalar first, e0 >= 0).

    Raises:
        WorkspaceError: unreachable or singular pose (time and, where known, limb or leg).
    """
    return solve_with_report(params, traj, variant)[0]
