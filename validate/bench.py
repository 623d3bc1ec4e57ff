"""`make bench`: samples per second of every model, medians over repeats, beside the floors.

Writes `reports/bench.md` (not gated: timings are noisy) and prints the same table. The floors
are the project's targets for this 2-core machine; a figure that misses its floor is marked MISS.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import tripteron_rps as tr
from tripteron_rps.output import write_text_atomic

from .reportdir import CARRY_OVER, MARKER, ReportsFolder

ROOT = Path(__file__).resolve().parent.parent

# (mechanism, model, variant) -> floor in samples/s
FLOORS = {
    ("tripteron", "analytic", "modified"): 1e6,
    ("rps", "analytic", "modified"): 5e4,
    ("tripteron", "pinocchio", "modified"): 1e4,
    ("tripteron", "mujoco", "modified"): 1e4,
    ("tripteron", "pinocchio", "original"): 1e4,
    ("tripteron", "mujoco", "original"): 1e4,
    ("rps", "pinocchio", "modified"): 1e4,
    ("rps", "mujoco", "modified"): 1e4,
}
VALIDATE_FLOOR = 30.0  # [s] wall time of `make validate` on the catalogue
#: Long trajectories: eq. (71) of the catalogue run for these durations [s] -> wall floor [s]
#: (None: not timed against a floor; the 10 s run must pass its gates).
#: duration [s] -> wall floor [s] (None: memory only). 199.999 s at the 1 ms step is 200,000
#: samples, `trajectory.MAX_SAMPLES`: the memory must be that of the 10 s run (chunks).
LONG = {10.0: None, 60.0: 120.0, 199.999: None}
LONG_HEADING = "## Long trajectories"


#: mechanism folder -> floor in us/sample, in each generic engine
GENERIC_FLOORS = {"cassie_like": 150.0}
#: The special Tripteron Pinocchio engine's us/sample where `GENERIC_FLOORS` was set [us].
GENERIC_REFERENCE_US = 50.0
GENERIC_ENGINES = ("pinocchio", "mujoco")
GENERIC_HEADING = "## Mechanism folders (generic engines)"

BENCH_TRAJECTORIES = {"tripteron": "tripteron_paper_eq71.toml", "rps": "rps_smooth.toml"}


def first_samples(load, n):
    """The first `n` samples of ``load(refine)``, the refinement doubled until it has that many."""
    refine = 1
    while len(traj := load(refine=refine)) < n:
        refine *= 2
    cut = slice(0, n)
    return dataclasses.replace(traj, t=traj.t[cut], q=traj.q[cut], qd=traj.qd[cut],
                               qdd=traj.qdd[cut])


def trajectory(mechanism, n):
    """The first `n` samples of a catalogue trajectory, refined until it has that many."""
    path = ROOT / "validate" / "trajectories" / BENCH_TRAJECTORIES[mechanism]
    return first_samples(lambda refine: tr.load_trajectory(path, refine=refine), n)


def time_model(mechanism, model, variant, n, repeats):
    """Median and spread (min, max) of seconds per call on `n` samples, after one warm-up."""
    params = tr.load_params(mechanism)
    traj = trajectory(mechanism, n)
    tr.solve_array(params, traj, model=model, variant=variant)  # warm-up: imports, model build
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        tr.solve_array(params, traj, model=model, variant=variant)
        times.append(time.perf_counter() - start)
    return statistics.median(times), min(times), max(times)


def time_validate():
    """Wall time of `python -m validate` on the catalogue, into a scratch folder [s]."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "validate", "--reports", tmp], cwd=ROOT,
                              capture_output=True, text=True)
        return time.perf_counter() - start, proc.returncode


#: engine cases timed in both environments (the Python API's, make's)
ENV_CASES = [("tripteron", "pinocchio"), ("tripteron", "mujoco"), ("rps", "pinocchio"),
             ("rps", "mujoco")]
API_MAKE_RATIO = 1.2  # the API's us/sample may be at most this times make's
#: variables that set a BLAS thread count: unset for the API run, as in a user's shell
_BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _worker_cpu():
    """CPU seconds of this process's threads other than the main one (BLAS workers) [s]."""
    total, tasks = 0, Path("/proc/self/task")
    if not tasks.is_dir():  # not Linux: unknown
        return float("nan")
    for task in tasks.iterdir():
        if int(task.name) != os.getpid():
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])  # utime + stime [clock ticks]
    return total / os.sysconf("SC_CLK_TCK")


def engine_times(n, repeats):
    """Median us/sample of each `ENV_CASES` engine (modified variant) in this process.

    Returns:
        dict "mechanism/model" -> us/sample, and ``"worker_cpu"``: the CPU seconds the other
        threads (BLAS's) spent during the timed solves.
    """
    before = _worker_cpu()
    out = {f"{mech}/{model}": 1e6 * time_model(mech, model, "modified", n, repeats)[0] / n
           for mech, model in ENV_CASES}
    out["worker_cpu"] = _worker_cpu() - before
    return out


def time_environments(n, repeats, rounds=3):
    """us/sample of the engines through the Python API in a plain environment and under make.

    Each in a fresh interpreter: "api" with no BLAS thread variable set (a user's shell: the
    library limits its own solves, `tripteron_rps.blas`), "make" with ``OPENBLAS_NUM_THREADS=1``
    as the Makefile exports. The two alternate `rounds` times and the fastest round counts, so
    that a load from other processes in one round does not decide the comparison.

    Returns:
        dict "api" / "make" -> dict "mechanism/model" -> us/sample (and "worker_cpu" [s], the
        largest of the rounds).
    """
    out = {"api": {}, "make": {}}
    for _ in range(rounds):
        for name, extra in (("api", {}), ("make", {"OPENBLAS_NUM_THREADS": "1"})):
            env = {k: v for k, v in os.environ.items() if k not in _BLAS_VARS} | extra
            proc = subprocess.run([sys.executable, "-m", "validate.bench", "--engine-times-json",
                                   "--engine-samples", str(n), "--repeats", str(repeats)],
                                  cwd=ROOT, env=env, capture_output=True, text=True, check=True)
            for case, value in json.loads(proc.stdout.splitlines()[-1]).items():
                best = max if case == "worker_cpu" else min
                out[name][case] = best(out[name].get(case, value), value)
    return out


def environment_lines(times):
    """Markdown table of `time_environments`, with the ratio against `API_MAKE_RATIO`."""
    lines = ["", "Engines through the Python API (no BLAS thread variable set) and under make "
             "(`OPENBLAS_NUM_THREADS=1`), us/sample, each in a fresh interpreter (fastest of "
             "alternating rounds):", "",
             "| engine | API | make | API / make | |", "| --- | --- | --- | --- | --- |"]
    for case, make in times["make"].items():
        if case == "worker_cpu":
            continue
        api = times["api"][case]
        mark = "ok" if api <= API_MAKE_RATIO * make else "MISS"
        lines.append(f"| {case} | {api:.3g} | {make:.3g} | {api / make:.2f} | {mark} |")
    lines += ["", f"CPU time of threads other than the main one (BLAS workers) during the "
              f"API's solves: {times['api']['worker_cpu']:.2f} s; under make: "
              f"{times['make']['worker_cpu']:.2f} s."]
    return lines


def generic_trajectories():
    """Catalogue trajectories of the mechanism folders: name -> path (the first by file name)."""
    from tripteron_rps.trajectory import peek_mechanism  # lazy: the engine-times runs skip it

    from .generic import is_generic

    out = {}
    for path in sorted((ROOT / "validate" / "trajectories").glob("*.toml")):
        if is_generic(path):
            out.setdefault(peek_mechanism(path), path)
    return out


def time_mechanism(mech, traj, model, repeats):
    """Median seconds of one `solve_mechanism` call on `traj`, after a warm-up call (build)."""
    from tripteron_rps.engines.registry import solve_mechanism

    solve_mechanism(mech, traj, model)  # warm-up: imports, MuJoCo's cached model
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        solve_mechanism(mech, traj, model)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def generic_section(n, repeats, reference_us=None):
    """The mechanism-folder section of bench.md: us/sample of each generic engine on `n` samples.

    One row per mechanism folder with a catalogue trajectory (`generic_trajectories`, refined
    until it has `n` samples); dof is the number of moving tree joints (Pinocchio's nv), the
    floor `GENERIC_FLOORS` applies to each engine. `reference_us`: the special Tripteron
    Pinocchio engine's us/sample in the same run; each floored row then also gets its ratio to
    it (the floor was set where that engine takes `GENERIC_REFERENCE_US`, so the ratio floor
    is floor / GENERIC_REFERENCE_US, which a slower or loaded machine does not move).
    """
    from tripteron_rps.mechanism import load_mechanism
    from tripteron_rps.mechanism.motion import load_motion

    lines = [GENERIC_HEADING, "", "`solve_mechanism` of each generic engine on the first "
             f"{n} samples of the folder's catalogue trajectory (refined until it has them), "
             f"us/sample, median of {repeats} calls after a warm-up call; MuJoCo's model is built "
             "once (cached), Pinocchio's in every call (a few ms, inside its figure).", "",
             "| mechanism | dof | closures | samples | pinocchio us/sample | mujoco us/sample "
             "| floor (us/sample) | mark |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    notes = []
    for name, path in generic_trajectories().items():
        mech = load_mechanism(name, relative_to=path.parent)
        traj = first_samples(functools.partial(load_motion, path, mech), n)
        us = [1e6 * time_mechanism(mech, traj, model, repeats) / len(traj.t)
              for model in GENERIC_ENGINES]
        floor = GENERIC_FLOORS.get(name)
        mark = "" if floor is None else ("ok" if max(us) <= floor else "MISS")
        lines.append(f"| {mech.name} | {len(mech.joints)} | {len(mech.closures)} | {len(traj.t)} | "
                     f"{us[0]:.3g} | {us[1]:.3g} | {'' if floor is None else f'{floor:g}'} | "
                     f"{mark} |")
        print(lines[-1], flush=True)
        if floor is not None and reference_us:
            ratio_floor = floor / GENERIC_REFERENCE_US
            ratios = [u / reference_us for u in us]
            notes.append(f"{mech.name} / the special Tripteron Pinocchio engine "
                         f"({reference_us:.3g} us/sample in this run): pinocchio "
                         f"{ratios[0]:.2f}x, mujoco {ratios[1]:.2f}x; floor {ratio_floor:.1f}x "
                         f"({floor:g} us where that engine takes {GENERIC_REFERENCE_US:g} us): "
                         f"{'ok' if max(ratios) <= ratio_floor else 'MISS'}")
    return lines + ([""] + notes if notes else [])


def long_trajectory(stop, folder):
    """The catalogue's eq. (71) file with its stop time set to `stop` [s], written in `folder`."""
    source = ROOT / "validate" / "trajectories" / BENCH_TRAJECTORIES["tripteron"]
    text = re.sub(r"(?m)^stop = .*$", f"stop = {stop!r}", source.read_text())
    path = Path(folder) / f"eq71_{stop:g}s.toml"
    path.write_text(text)
    return path


def time_long(stop, jobs):
    """`python -m validate` on eq. (71) run for `stop` seconds, in a scratch folder.

    Returns:
        (wall [s], CPU of the harness and its workers [s], largest resident set of one of its
        processes [MB], exit status).
    """
    with tempfile.TemporaryDirectory() as tmp:
        path = long_trajectory(stop, tmp)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "validate", str(path), "--reports",
                               str(Path(tmp) / "reports"), "--jobs", str(jobs)], cwd=ROOT,
                              capture_output=True, text=True)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return wall, cpu, after.ru_maxrss / 1024, proc.returncode


def long_section(jobs):
    """The long-trajectory section of bench.md (runs each of `LONG`)."""
    lines = [LONG_HEADING, "", f"`python -m validate FILE --jobs {jobs}` on the catalogue's eq. "
             "(71) with `stop` set to the duration (the windowed drift replay makes the gates "
             "independent of it); CPU is the harness and its workers together, memory the "
             "largest resident set of one process, load avg the machine's 1-minute load "
             "average (the larger of before and after: other processes sharing the cores "
             "stretch the wall time, not the CPU time).", "",
             "| duration | samples | wall | CPU | max RSS | exit | load avg | floor (wall) | |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for stop, floor in LONG.items():
        load = os.getloadavg()[0]
        wall, cpu, rss, status = time_long(stop, jobs)
        load = max(load, os.getloadavg()[0])
        mark = "" if floor is None else ("ok" if wall <= floor and status == 0 else "MISS")
        lines.append(f"| {stop:g} s | {int(round(stop / 1e-3)) + 1} | {wall:.1f} s | {cpu:.1f} s "
                     f"| {rss:.0f} MB | {status} | {load:.1f} | "
                     f"{'' if floor is None else f'{floor:.0f} s'} | {mark} |")
        print(lines[-1], flush=True)
    return lines


def main(argv=None):
    """Run the benchmark; write reports/bench.md."""
    p = argparse.ArgumentParser(prog="python -m validate.bench", description=__doc__)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--analytic-samples", type=int, default=100_000)
    p.add_argument("--engine-samples", type=int, default=1_000)
    p.add_argument("--no-validate", action="store_true", help="skip timing `make validate`")
    p.add_argument("--no-long", action="store_true", help="skip the long trajectories")
    p.add_argument("--no-generic", action="store_true",
                   help="skip the mechanism folders (generic engines)")
    p.add_argument("--long-only", action="store_true",
                   help="only (re)measure the long trajectories: replace that section of --out")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="--jobs of the long runs (default: the number of cores)")
    p.add_argument("--out", default=str(ROOT / "reports" / "bench.md"))
    p.add_argument("--engine-times-json", action="store_true",
                   help="only print the engines' us/sample as JSON (`time_environments`)")
    args = p.parse_args(argv)
    if args.engine_times_json:
        print(json.dumps(engine_times(args.engine_samples, args.repeats)))
        return 0
    if args.long_only:
        old = Path(args.out).read_text() if Path(args.out).is_file() else "# Benchmark\n"
        head = old.split(LONG_HEADING)[0].rstrip("\n")
        text = head + "\n\n" + "\n".join(long_section(args.jobs)) + "\n"
        write_bench(args.out, text)
        return 0
    rows, rates = [], {}
    for (mech, model, variant), floor in FLOORS.items():
        n = args.analytic_samples if model == "analytic" else args.engine_samples
        med, lo, hi = time_model(mech, model, variant, n, args.repeats)
        rate = n / med
        rates[(mech, model, variant)] = rate
        mark = "ok" if rate >= floor else "MISS"
        rows.append(f"| {mech} | {model} | {variant} | {n} | {rate:.3g} | {1e6 / rate:.3g} | "
                    f"{n / hi:.3g} - {n / lo:.3g} | {floor:.0e} | {mark} |")
        print(rows[-1], flush=True)
    lines = ["# Benchmark", "", f"`make bench` on {os.cpu_count()} cores; medians of "
             f"{args.repeats} repeats after a warm-up call; not gated (timings are noisy).", "",
             "| mechanism | model | variant | samples | samples/s | us/sample | range (samples/s) "
             "| floor (samples/s) | |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
             *rows, "", "Ratios measured in the same run (samples/s of the analytical model over "
             "the engine's):", ""]
    for mech in ("tripteron", "rps"):
        a = rates[(mech, "analytic", "modified")]
        for model in ("pinocchio", "mujoco"):
            ratio = a / rates[(mech, model, "modified")]
            lines.append(f"- {mech}: analytic / {model} = {ratio:.0f}")
    lines += environment_lines(time_environments(args.engine_samples, args.repeats))
    if not args.no_generic:
        lines += ["", *generic_section(args.engine_samples, args.repeats,
                                       1e6 / rates[("tripteron", "pinocchio", "modified")])]
    if not args.no_validate:
        wall, status = time_validate()
        mark = "ok" if wall <= VALIDATE_FLOOR else "MISS"
        lines += ["", f"`python -m validate` on the catalogue: {wall:.1f} s wall (exit {status}), "
                  f"floor {VALIDATE_FLOOR:.0f} s: {mark}"]
    if not args.no_long:
        lines += ["", *long_section(args.jobs)]
    text = "\n".join(lines) + "\n"
    print(text)
    write_bench(args.out, text)
    return 0


def write_bench(out, text):
    """Write bench.md whole (a temporary sibling renamed over it), under the reports lock.

    In a reports folder of the harness (its marker present) the folder's lock is held, so a
    validate run swapping the folder cannot lose the file; elsewhere it is a plain file.
    """
    out = Path(out)
    folder = ReportsFolder(out.parent)
    if (out.parent / MARKER).is_file() and out.name in CARRY_OVER:
        with folder.locked():
            write_text_atomic(out, text)
    else:
        write_text_atomic(out, text)


if __name__ == "__main__":
    sys.exit(main())
