"""`reports/results.csv` (one row per pair x quantity group) and `reports/README.md` from it."""

from __future__ import annotations

import io
import json
import platform

import numpy as np
import pandas as pd

from tripteron_rps.columns import column_groups

from .compare import RESULT_COLUMNS, model_pairs
from .gates import CHECK_TIERS, load_tiers
from .units import BUILTIN_MECHANISMS, quantity_unit, unit_of

# quantity -> what its columns are (the reports' units table; docs/columns.md says it all)
MEANINGS = {
    "act": "actuator forces `act_*` (along the rail / leg / joint axis; N m for a revolute)",
    "pose": "3-RPS platform pose: centroid `px, py, pz` [m], unit quaternion `e0..e3` [-]",
    "joint_force": "forces `<joint>_f{x,y,z}` of every tree joint (world frame)",
    "joint_moment": "moments `<joint>_m{x,y,z}` about each joint origin (world frame)",
    "loop_force": "forces `loop<k>_f{x,y,z}` of each closure (world frame)",
    "loop_moment": "moments `loop<k>_m{x,y,z}` about C_B's origin (world frame)",
    "lock": "reactions `lock_<joint>` of the locked joints",
    "pu_force@tripteron": "`pu_{x,y,z}_f*`: slider on upper link, about the slider revolute R1",
    "ul_force@tripteron": "`ul_{x,y,z}_f*`: upper on lower link, about the elbow R2",
    "le_force@tripteron": "`le_{x,y,z}_f*`: lower link on end-effector, about its joint centre",
    "rl_force@rps": "`rl_{1,2,3}_f*`: base on lower leg, about the revolute centre A_k",
    "pu_force@rps": "`pu_{1,2,3}_f*`: lower on upper leg, about the upper rod's lower end",
    "sp_force@rps": "`sp_{1,2,3}_f*`: upper leg on platform, about the ball centre B_k",
    "energy": "power balance sum(act * actuated rate) - d/dt(T + V)",
    "forward_acc": "actuated accelerations of the forward dynamics under the analytical forces",
    "drift_window": "RK4 replay's worst position drift over windows restarted from the exact "
                    "state",
}


def versions():
    """Versions printed in the report header."""
    import importlib.metadata as md

    import tripteron_rps

    try:
        own = md.version("tripteron-rps")
    except md.PackageNotFoundError:  # run from a checkout (PYTHONPATH), not installed
        own = tripteron_rps.__version__
    # Python's feature release only: the patch level does not change the numerics, and the
    # packages are the lock's (requirements.lock), so the file changes only when the lock does
    out = {"tripteron-rps": own, "python": ".".join(platform.python_version_tuple()[:2])}
    for name in ("numpy", "mujoco", "pin"):
        out[name] = md.version(name)
    return out


def _fmt(x):
    return "" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.3e}"


def results_frame(rows):
    """Rows sorted as section 8 says: mechanism, trajectory, pair order, quantity order."""
    from .generic import QUANTITIES
    from .models import BUILTIN

    df = pd.DataFrame(rows, columns=RESULT_COLUMNS)
    # further pairs (the researcher's models) and models keep the order they first appear in
    extra_pairs = list(dict.fromkeys((r.model_a, r.model_b) for r in df.itertuples()))
    extra_models = list(dict.fromkeys(df.model_a))

    def pair_rank(r):
        pairs = model_pairs(r.mechanism)
        key = (r.model_a, r.model_b)
        return pairs.index(key) if key in pairs else len(pairs) + 1 + extra_pairs.index(key)

    def model_rank(name):
        return BUILTIN.index(name) if name in BUILTIN else len(BUILTIN) + extra_models.index(name)

    checks = list(CHECK_TIERS)
    df["_m"] = [BUILTIN_MECHANISMS.index(m) if m in BUILTIN_MECHANISMS else 2
                for m in df.mechanism]
    df["_p"] = [pair_rank(r) for r in df.itertuples()]
    df["_c"] = [0 if r.model_b != "-" else 1 + model_rank(r.model_a) for r in df.itertuples()]
    order = {m: {q: i for i, q in enumerate([*column_groups(m), *checks])}
             for m in BUILTIN_MECHANISMS}
    generic = {q: i for i, q in enumerate([*QUANTITIES, *checks])}
    df["_q"] = [order.get(r.mechanism, generic).get(r.quantity, len(generic))
                for r in df.itertuples()]
    df = df.sort_values(["_m", "mechanism", "trajectory", "_c", "_p", "_q"], kind="stable")
    return df[RESULT_COLUMNS].reset_index(drop=True)


def results_csv(df):
    """The CSV text: numbers as %.3e, empty tol for ungated rows, verdicts True/False."""
    out = df.copy()
    for col in ("rmse", "max_abs", "tol"):
        out[col] = [_fmt(v) for v in out[col]]
    buf = io.StringIO()
    out.to_csv(buf, index=False, lineterminator="\n")
    return buf.getvalue()


def read_results(text):
    """Parse a results.csv text back into a frame (tol empty -> NaN)."""
    return pd.read_csv(io.StringIO(text), dtype={"trajectory": str, "passed": bool})


def render_readme(results_text, env, seconds=None, models=None):
    """Markdown report from the results CSV text, versions (`env`) and the researcher's models.

    `models`: name -> {source, left_out} (``models.json``), or None.
    """
    df = read_results(results_text)
    tiers = load_tiers()
    lines = ["# Validation report", "",
             "Generated by `make validate` (`python -m validate`) from `results.csv`; do not edit.",
             "", "Versions: " + ", ".join(f"{k} {v}" for k, v in env.items()) + ".", "",
             "Every figure is the RMSE and the max abs error over all samples and all columns of",
             "the group; `tol` is the RMSE tolerance of the row's tier (max abs tolerance in the",
             "tier table below); an empty `tol` marks the over-constrained Tripteron's joint",
             "moments, which are indeterminate and reported without a gate.", "",
             "## Tolerance tiers (`validate/gates.toml`)", "",
             "| tier | RMSE tol | max abs tol | unit |", "| --- | --- | --- | --- |"]
    for t in tiers.values():
        lines.append(f"| {t.name} | {t.rmse:.1e} | {t.max_abs:.1e} | {t.unit} |")
    verdict = "all gates pass" if df.passed.all() else f"{(~df.passed).sum()} rows FAIL"
    lines += ["", f"**Verdict: {verdict}** ({len(df)} rows).", ""]
    lines += _units_table(df) + _models_section(models)
    titles = {"tripteron": "Tripteron (3-PRRR)", "rps": "3-RPS"}
    for mech in dict.fromkeys(df.mechanism):
        sub = df[df.mechanism == mech]
        lines += [f"## {titles.get(mech, mech)}", ""] + _pair_table(mech, sub) + [""]
        if (sub.model_b == "-").any():
            lines += _check_table(mech, sub) + [""]
        lines += [f"LaTeX (booktabs, siunitx): [`tables/{mech}.tex`](tables/{mech}.tex).", "",
                  "Figures (every model overlaid; bottom row |model - reference|, log scale):",
                  ""]
        lines += [f"- `{t}`: [PNG](plots/{t}.png), [PDF](plots/{t}.pdf)"
                  for t in dict.fromkeys(sub.trajectory)] + [""]
    lines += _notes()
    return "\n".join(lines).rstrip() + "\n"


def _units_table(df):
    """The unit of every quantity group of the report (the CSV's figures carry none)."""
    lines = ["## Units", "",
             "Every figure is in the unit of its quantity group (SI; the columns, signs and "
             "frames: `docs/columns.md` of tripteron-rps).", "",
             "| quantity | unit | columns |", "| --- | --- | --- |"]
    for mech_q in dict.fromkeys(zip(df.mechanism, df.quantity, strict=True)):
        mech, q = mech_q
        # a built-in joint's moments are about the same point as its forces: one text for both
        joint = f"{q.rsplit('_', 1)[0]}_force@{mech}"
        meaning = MEANINGS.get(q) or MEANINGS.get(joint, "")
        if q.endswith("_moment") and joint in MEANINGS:
            meaning = meaning.replace("_f*", "_m*")
        line = f"| {q} | {unit_of(q, mech)} | {meaning} |"
        if line not in lines:
            lines.append(line)
    return lines + [""]


def _models_section(models):
    """The researcher's models: where each comes from and the columns it left out."""
    if not models:
        return []
    lines = ["## Your models", "", "Compared on the columns they provide; left out columns are "
             "not compared.", "", "| model | from | left out |", "| --- | --- | --- |"]
    lines += [f"| {name} | {info['source']} | {info['left_out']} |"
              for name, info in models.items()]
    return lines + [""]


def _cell(r):
    mark = "" if r.passed else " **FAIL**"
    return f"{r.rmse:.1e} / {r.max_abs:.1e}{mark}"


def _pair_table(mech, sub):
    """One table per mechanism: rows trajectory x model pair, columns the quantity groups."""
    pairs = sub[sub.model_b != "-"]
    quantities = list(dict.fromkeys(pairs.quantity))
    units = ", ".join(f"{q} [{unit_of(q, mech)}]" for q in quantities)
    lines = [f"Model agreement, {mech}: RMSE / max abs error per quantity group, every model "
             "pair (like the Tripteron paper's Table 2, which has one figure: 0.147 N).",
             "", f"Units: {units}. Gate: RMSE <= tol and max abs <= the tier's max "
             "(`roundoff`: 1e-10 / 1e-9); `-` = indeterminate, not gated.", "",
             "| trajectory | pair | " + " | ".join(quantities) + " | tol |",
             "|" + " --- |" * (3 + len(quantities))]
    for (traj, a, b), g in pairs.groupby(["trajectory", "model_a", "model_b"], sort=False):
        by_q = {r.quantity: r for r in g.itertuples()}
        cells = [_cell(by_q[q]) + ("" if not np.isnan(by_q[q].tol) else " (-)")
                 if q in by_q else "" for q in quantities]
        # the relative gates of the groups, in quantity order (a dict keeps the order)
        tols = dict.fromkeys(f"{r.tol:.0e}" for r in g.itertuples() if not np.isnan(r.tol))
        lines.append(f"| {traj} | {a} vs {b} | " + " | ".join(cells) + f" | {', '.join(tols)} |")
    return lines


def _check_cell(r):
    if r.n_samples == 0:
        return "left out (see the notes)"
    return f"{_cell(r)} (tol {r.tol:.0e})" if not np.isnan(r.tol) else f"{_cell(r)} (not gated)"


def _check_table(mech, sub):
    """Checks of one model (energy balance, forward accelerations, RK4 drift)."""
    one = sub[sub.model_b == "-"]
    checks = [q for q in CHECK_TIERS if q in set(one.quantity)]
    lines = [f"Checks of one model, {mech}: RMSE / max abs ("
             + ", ".join(f"{q} [{quantity_unit(q)}]" for q in checks) + "); tol is the RMSE "
             "tolerance of the check's tier.", "",
             "| trajectory | model | " + " | ".join(checks) + " |",
             "|" + " --- |" * (2 + len(checks))]
    for (traj, a), g in one.groupby(["trajectory", "model_a"], sort=False):
        by_q = {r.quantity: r for r in g.itertuples()}
        cells = [_check_cell(r) if (r := by_q.get(q)) is not None else "" for q in checks]
        lines.append(f"| {traj} | {a} | " + " | ".join(cells) + " |")
    return lines


def _notes():
    from tripteron_rps.engines.mujoco_engine import build as mjcf

    soft = f"solref {mjcf.SOLREF}, solimp {mjcf.SOLIMP}"
    return ["## Notes on the checks", "",
            "- `energy`: sum(act * actuated rate) - d/dt(T + V), with d/dt(T + V) from the exact",
            "  rates of the trajectory's motion; round-off for an exact model.",
            "- `forward_acc`: the analytical actuator forces fed to the engine's forward dynamics",
            "  at each sample (Pinocchio `constraintDynamics`; MuJoCo `mj_forward` with soft",
            f"  constraints, {soft}); error of the actuated accelerations.",
            "- `drift_window`: RK4 forward simulation under the analytical forces (sampled on the",
            "  half-step grid), restarted from the trajectory's exact state every 0.5 s; the",
            "  figure of a window is the largest distance of the end-effector (Tripteron) or the",
            "  platform centroid (3-RPS) from the trajectory in it, max abs is the worst window,",
            "  RMSE the RMS over the windows (n_samples: the number of windows). The mechanisms",
            "  are open-loop unstable under prescribed forces, so a fixed window measures the",
            "  model, not the trajectory's length. The replay runs on every TOML trajectory and on",
            "  a CSV whose time grid is uniform and which gives both derivative levels (every",
            "  second sample is an RK4 step); otherwise its row has no figures (left out; the",
            "  reason is printed by `python -m validate`).",
            ""]


def write_reports(folder, rows, env, models=None):
    """Write results.csv, versions.json, README.md, tables/<mechanism>.tex into `folder`.

    The cases write the plots; models.json is written when the researcher's models ran.
    """
    from . import latex

    text = results_csv(results_frame(rows))
    (folder / "results.csv").write_text(text)
    (folder / "versions.json").write_text(json.dumps(env, indent=1) + "\n")
    if models:
        (folder / "models.json").write_text(json.dumps(models, indent=1) + "\n")
    (folder / "README.md").write_text(render_readme(text, env, models=models))
    latex.write(folder, text)
    return text
