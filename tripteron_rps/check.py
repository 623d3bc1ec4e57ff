"""`tripteron-rps check MECHANISM`: what the engines see in a section-9 mechanism folder.

The report (stdout) lists the joints, the closures with their residuals at the assembled
pose, constraint rows and rank, mobility, actuated and idle directions, suggested locks, the
condition number of [S J^T] and the assembled configuration as a yaml snippet. Problems are
`error:` lines (stderr) naming the closures, joints, frames or keys at fault.
"""

from __future__ import annotations

import numpy as np

from . import closed_loop as cl
from .blas import single_thread
from .errors import TripteronRpsError
from .mechanism import structure
from .mechanism.description import load_mechanism


def _fmt(x):
    return f"{x:.3g}"


def _snippet(pm, q, p):
    p("initial_configuration:")
    for j in pm.mech.joints:
        v = float(q[pm.idx[j.name]])
        if abs(v) > 1e-15:
            p(f"  {j.name}: {v:.15g}")


def _suggest_assembly(pm, p, starts=24):
    """Search assembled poses from random starts (every joint free); print the nearest one."""
    found = structure.search_assembly(pm, starts=starts)
    if not found:
        p(f"no assembled pose found from {starts} random starts either: the closures (frames "
          "or kinds) are probably wrong")
        return
    p(f"{len(found)} assembled pose(s) found by Newton from {starts} random starts; the one "
      "nearest the URDF zero (paste it, then run check again):")
    _snippet(pm, found[0][0], p)


def check(path_or_name, out, err):
    """Write the report of one mechanism folder; returns the exit status (0 usable, 2 not).

    Args:
        path_or_name: Catalogue name or folder path.
        out: Stream of the report lines.
        err: Stream of the ``error:`` lines.
    """
    with single_thread():  # the rows are small (kangaroo_like: 66 x 63): one BLAS thread
        return _check(path_or_name, out, err)


def _check(path_or_name, out, err):
    from .engines.pinocchio_engine.generic import NEWTON_TOL, PinocchioMechanism

    try:
        mech = load_mechanism(path_or_name)
        pm = PinocchioMechanism(mech)
    except TripteronRpsError as exc:
        print(f"error: {exc}", file=err)
        return 2
    errors = []
    p = lambda line="": print(line, file=out)  # noqa: E731
    p(f"mechanism {mech.name}: {mech.folder}")
    if mech.description:
        p(f"  {mech.description}")
    p(f"tree {mech.urdf_path.name}: root link {mech.root_link} (welded to the world), "
      f"{len(mech.joints)} moving joints")
    for j in mech.joints:
        role = ("actuated" if j.name in mech.actuated else
                "locked" if j.name in mech.locked else "passive")
        p(f"  {j.name:32s} {j.type:10s} {j.parent} -> {j.child}  ({role})")
    result = cl.newton(pm.evaluate, pm.q_init[None], pm.free, tol=NEWTON_TOL)
    q, res = result.q[0], result.res[0]
    p(f"closures ({len(mech.closures)}), residual at the assembled pose "
      f"(Newton from initial_configuration, {int(result.iterations[0])} steps):")
    k = 0
    for c, n in zip(mech.closures, pm.rows, strict=True):
        pos = float(np.abs(res[k:k + 3]).max())
        ang = float(np.abs(res[k + 3:k + n]).max()) if n > 3 else 0.0
        k += n
        ok = max(pos, ang) <= NEWTON_TOL
        p(f"  loop{c.index} {c.kind:9s} {c.frame_a} ({c.link_a}) -> {c.frame_b} ({c.link_b}): "
          f"|c| = {_fmt(pos)} m, {_fmt(ang)} rad{'' if ok else '  NOT CLOSED'}")
        if not ok:
            errors.append(f"closure {c.index} ({c.frame_a} -> {c.frame_b}, {c.kind}) cannot be "
                          f"closed from initial_configuration: residual {_fmt(pos)} m, "
                          f"{_fmt(ang)} rad (check the frames and the closure kind, or give a "
                          "better initial_configuration)")
    lock_res = res[k:]
    if lock_res.size and np.abs(lock_res).max() > NEWTON_TOL:
        errors.append(f"the locks cannot be held: residual {_fmt(np.abs(lock_res).max())}")
    if errors:  # the structure of an unassembled pose means nothing
        _suggest_assembly(pm, p)
        print(f"error: {mech.yaml_path}: {'; '.join(errors)}", file=err)
        p("not usable: the loops do not close")
        return 2
    st = structure.structure(pm, q)
    n_loop = sum(pm.rows)
    p(f"constraint rows: {st.rows} ({n_loop} closure, {len(mech.locked)} lock), rank {st.rank}"
      + (f" ({st.rows - st.rank} redundant: loop wrenches not unique)"
         if st.rank < st.rows else ""))
    p(f"mobility: {st.mobility} ({len(mech.actuated)} actuated: {', '.join(mech.actuated)}; "
      f"{len(st.idle)} idle)")
    for i, joints in enumerate(st.idle, start=1):
        p(f"  idle direction {i}: moves {', '.join(joints)}")
    if st.locks:
        locks = ", ".join(list(mech.locked) + st.locks)
        p(f"suggested locks: locked_joints: [{locks}]")
        parts = "; ".join(f"idle direction {i} moves {', '.join(joints)}"
                          for i, joints in enumerate(st.idle, start=1))
        errors.append(f"{len(st.idle)} idle direction(s), motions with every actuator locked "
                      f"(a rod spinning, or a loop no actuator drives): {parts}; lock one joint "
                      f"of each, add locked_joints: [{locks}]")
    if st.dependent:
        errors.append(f"dependent actuators: the forces of {', '.join(st.dependent_actuators)} "
                      f"are not unique ({len(mech.actuated)} actuators, mobility "
                      f"{st.mobility}: drop one of them from name_mot, or it moves no "
                      "independent direction)")
    p(f"cond [S J^T] = {_fmt(st.cond)}; passive block s_min/s_max = {_fmt(st.measure)}")
    p("assembled configuration (yaml, for initial_configuration):")
    _snippet(pm, q, p)
    if errors:  # one line per bad file
        print(f"error: {mech.yaml_path}: {'; '.join(errors)}", file=err)
    p("usable" if not errors else f"not usable: {len(errors)} error(s)")
    return 2 if errors else 0
