"""Per-trajectory figures like the papers' (Tripteron Figs. 7-9, 3-RPS Fig. 4), PNG and PDF.

Every model is overlaid. Top row: the quantity of each model (lines: the reference model, the
analytical one when it ran; markers: the others). Bottom row: |model - reference| on a log
scale (its envelope over runs of samples on a dense trajectory), so a round-off agreement is
visible as ~1e-13. The legend sits outside the axes.

Indeterminate quantities are not drawn: the over-constrained Tripteron's joint moments (three
self-stress couples, minimum-norm in the engines) and, for a mechanism folder, the columns its
engines mark indeterminate; the title says so.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tripteron_rps.columns import COLUMNS  # noqa: E402


def _vec(joint, member, kind):
    return [f"{joint}_{member}_{kind}{c}" for c in "xyz"]


# (title, unit, {label: [column names summed as a vector norm, or one signed column]})
PANELS = {
    "tripteron": [
        ("actuator forces", "N", {m: [f"act_{m}"] for m in "xyz"}),
        ("|slider-upper link joint force|", "N", {m: _vec("pu", m, "f") for m in "xyz"}),
        ("|upper-lower link moment|", "N m", {m: _vec("ul", m, "m") for m in "xyz"}),
    ],
    "rps": [
        ("actuator forces", "N", {k: [f"act_{k}"] for k in "123"}),
        ("|cut-joint force| (multipliers)", "N", {k: _vec("sp", k, "f") for k in "23"}),
        ("|base revolute force|", "N", {k: _vec("rl", k, "f") for k in "123"}),
        ("platform centroid", "m", {c: [f"p{c}"] for c in "xyz"}),
        ("platform orientation (quaternion)", "-", {e: [e] for e in ("e1", "e2", "e3")}),
    ],
}
MARKERS = {"pinocchio": "o", "mujoco": "x", "pinocchio-original": "s", "mujoco-original": "+"}
OTHER_MARKERS = ("^", "v", "D", "*", "<", ">")
PNG_META = {"Software": None}
ENVELOPE_BLOCKS = 250  # the bottom row draws the max |difference| over this many runs of samples
LEGEND_WIDTH = 1.9  # in: the figure's right margin, holding the legend
PDF_META = {"Creator": None, "Producer": None, "CreationDate": None}
#: Samples of each model a figure holds at most: a longer trajectory is drawn at every k-th
#: sample (`Decimated`; the title says so), so its memory does not grow with the duration.
PLOT_SAMPLES = 10000


def plot_every(n, limit=PLOT_SAMPLES):
    """The stride k at which a figure draws `n` samples (1: every sample)."""
    return max(1, -(-n // limit))


class Decimated:
    """Every k-th sample (`plot_every`) of each model's table, gathered chunk by chunk."""

    def __init__(self, n):
        self.every = plot_every(n)
        self.parts = {}

    def add(self, rows, tables):
        """One chunk: its rows slice of the trajectory and model name -> its table."""
        offset = -rows.start % self.every
        for name, table in tables.items():
            self.parts.setdefault(name, []).append(np.array(table[offset::self.every]))

    def tables(self):
        """Model name -> its rows at the stride, whole trajectory."""
        return {name: np.concatenate(parts) for name, parts in self.parts.items()}


def _series(table, index, cols):
    values = table[:, [index[c] for c in cols]]
    return values[:, 0] if len(cols) == 1 else np.linalg.norm(values, axis=1)


def _envelope(t, d, blocks=ENVELOPE_BLOCKS):
    """The max of `d` over `blocks` consecutive runs of samples (at their mean time).

    A dense trajectory's differences (thousands of samples of round-off) would fill the bottom
    row solid; their envelope shows the same worst case, readable, in a small PDF.
    """
    k = -(-len(t) // blocks)
    if k <= 1:
        return t, d
    n = len(t) // k * k
    tb, db = t[:n].reshape(-1, k).mean(axis=1), d[:n].reshape(-1, k).max(axis=1)
    if n < len(t):
        tb, db = np.append(tb, t[n:].mean()), np.append(db, d[n:].max())
    return tb, db


def _marker(name, others):
    if name in MARKERS:
        return MARKERS[name]
    return OTHER_MARKERS[others.index(name) % len(OTHER_MARKERS)]


def _reference(tables):
    return "analytic" if "analytic" in tables else next(iter(tables))


def _panel(top, bottom, t, tables, index, title, unit, members, skip=()):
    """Draw one quantity: every model (top) and its distance from the reference (bottom)."""
    ref_name = _reference(tables)
    others = [n for n in tables if n not in MARKERS and n != ref_name]
    every = max(1, len(t) // 40)
    bottom.set_yscale("log")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, (member, cols) in enumerate(members.items()):
        color = colors[c % len(colors)]
        ref = _series(tables[ref_name], index, cols)
        if np.isnan(ref).all():
            continue
        top.plot(t, ref, color=color, lw=1.2, label=member)
        for name, table in tables.items():
            if name == ref_name or name in skip:
                continue
            y = _series(table, index, cols)
            if np.isnan(y).all():
                continue
            top.plot(t[::every], y[::every], _marker(name, others), color=color, ms=3,
                     mfc="none")
            bottom.plot(*_envelope(t, np.maximum(np.abs(y - ref), 1e-17)), lw=0.8, color=color,
                        ls="-" if name.startswith("pinocchio") else "--")
    # the members' colours above the axes, the models' markers in the figure's margin
    top.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=max(1, len(members)),
               fontsize=7, frameon=False, handlelength=1.5, borderaxespad=0.1)
    top.set_title(title, fontsize=10, pad=16)
    top.set_ylabel(f"[{unit}]")
    bottom.set_ylabel(f"|model - {ref_name}| [{unit}]")
    bottom.set_xlabel("t [s]")
    bottom.set_ylim(1e-17, None)
    top.grid(alpha=0.3)
    bottom.grid(alpha=0.3)


def _figure(n_panels):
    """Two rows of `n_panels` axes (quantities; differences), room for the legend on the right."""
    return plt.subplots(2, n_panels, figsize=(4.2 * n_panels + LEGEND_WIDTH, 6.0), sharex=True,
                        squeeze=False)


def _save(fig, axes, out, title, pdf, tables):
    from matplotlib.lines import Line2D

    ref_name = _reference(tables)
    others = [n for n in tables if n not in MARKERS and n != ref_name]
    handles = {f"{ref_name} (line)": Line2D([], [], color="0.3", lw=1.2)}
    for name in tables:
        if name != ref_name:
            handles[name] = Line2D([], [], color="0.3", ls="", marker=_marker(name, others),
                                   ms=4, mfc="none")
    handles["|diff|: solid pinocchio"] = Line2D([], [], color="0.3", lw=0.8)
    handles["|diff|: dashed others"] = Line2D([], [], color="0.3", lw=0.8, ls="--")
    labels = list(handles)
    fig.suptitle(title, fontsize=11)
    # a fixed layout (no tight-bbox pass: each one is a full draw) with a right margin of
    # LEGEND_WIDTH inches for the legend, outside every axes, never over the data
    width = fig.get_figwidth()
    fig.subplots_adjust(left=0.95 / width, right=1 - LEGEND_WIDTH / width, bottom=0.09,
                        top=0.86, wspace=2.0 / (width / len(axes[0])), hspace=0.08)
    fig.legend(list(handles.values()), list(labels), loc="center left",
               bbox_to_anchor=(1 - (LEGEND_WIDTH - 0.1) / width, 0.5), fontsize=7,
               frameon=False)
    fig.savefig(out, dpi=80, metadata=PNG_META)
    if pdf:
        fig.savefig(out.with_suffix(".pdf"), metadata=PDF_META)
    plt.close(fig)


def plot_case(traj, tables, out, pdf=True, every=1):
    """Write the figure of one trajectory of a built-in mechanism to `out` (PNG) and its PDF.

    Args:
        traj: the trajectory.
        tables: model name -> array (N, len(COLUMNS)) (NaN where a model left a column out),
            or every `every`-th row of it (`Decimated`).
        out: the PNG path (`pathlib.Path`); the PDF gets the same name with ``.pdf``.
        pdf: also write the PDF.
        every: the stride of the rows in `tables` (the title then says so).
    """
    mech = traj.mechanism
    index = {c: i for i, c in enumerate(COLUMNS[mech])}
    panels = PANELS[mech]
    fig, axes = _figure(len(panels))
    originals = [n for n in tables if n.endswith("-original")]
    for j, (title, unit, members) in enumerate(panels):
        moments = unit == "N m"
        _panel(axes[0, j], axes[1, j], traj.t[::every], tables, index, title, unit, members,
               skip=originals if moments else ())
    note = (" (original variant's moments: indeterminate, not drawn)"
            if originals and any(u == "N m" for _, u, _ in panels) else "")
    if every > 1:
        note += f" (every {every}th of {len(traj)} samples drawn)"
    _save(fig, axes, out, f"{mech}: {traj.name}{note}", pdf, tables)


def worst_joint(tables, joints, index):
    """The tree joint whose wrench differs most between two models.

    The max abs difference of any of its columns (`joints`: joint -> columns); where every
    model agrees exactly, the joint with the largest wrench.
    """
    names = list(tables)

    def score(joint):
        idx = [index[c] for c in joints[joint]]
        diff = max((np.nanmax(np.abs(tables[a][:, idx] - tables[b][:, idx]), initial=0.0)
                    for i, a in enumerate(names) for b in names[i + 1:]), default=0.0)
        return diff, np.nanmax(np.abs(tables[names[0]][:, idx]), initial=0.0)

    return max(joints, key=score)


def plot_generic(mechanism, traj, tables, columns, groups, indeterminate, out, pdf=True):
    """One figure per trajectory of a mechanism folder: its actuators and its worst joint.

    Args:
        mechanism: the mechanism's name.
        traj: the trajectory.
        tables: model name -> array (N, len(columns)).
        columns: the mechanism's output columns.
        groups: quantity -> columns (`generic.groups`).
        indeterminate: columns not drawn (redundant closures).
        out: the PNG path; the PDF beside it.
        pdf: also write the PDF.
    """
    index = {c: i for i, c in enumerate(columns)}
    acts = {c.removeprefix("act_"): [c] for c in groups.get("act", [])}
    joints = {}  # joint -> its determinate wrench columns
    for c in groups.get("joint_force", []) + groups.get("joint_moment", []):
        if c not in indeterminate:
            joints.setdefault(c.rsplit("_", 1)[0], []).append(c)
    panels = [("actuators", "N, N m", acts)]
    joint = worst_joint(tables, joints, index) if joints else None
    if joint is not None:
        for kind, title, unit in (("_f", "force", "N"), ("_m", "moment", "N m")):
            cols = [c for c in joints[joint] if c[-3:-1] == kind]
            if cols:
                panels.append((f"|{joint} {title}| (worst joint)", unit, {joint: cols}))
    fig, axes = _figure(len(panels))
    for j, (title, unit, members) in enumerate(panels):
        _panel(axes[0, j], axes[1, j], traj.t, tables, index, title, unit, members)
    note = " (indeterminate columns not drawn)" if indeterminate else ""
    _save(fig, axes, out, f"{mechanism}: {traj.name}{note}", pdf, tables)
