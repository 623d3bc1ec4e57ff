"""`make bench`'s API-vs-make section: what it measures and how it marks a miss (no timing
asserts: the figures themselves are noisy and go to reports/bench.md, not into a gate)."""

from __future__ import annotations

import json

from validate import bench


def test_engine_times_json_covers_every_engine_case(capsys):
    assert bench.main(["--engine-times-json", "--engine-samples", "8", "--repeats", "1"]) == 0
    times = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert set(times) == {f"{m}/{e}" for m, e in bench.ENV_CASES} | {"worker_cpu"}
    assert all(v > 0 for k, v in times.items() if k != "worker_cpu")
    assert times["worker_cpu"] >= 0


def test_environment_lines_mark_an_api_slower_than_the_ratio():
    cases = {"tripteron/mujoco": 50.0, "rps/pinocchio": 50.0}
    api = {"tripteron/mujoco": 59.0, "rps/pinocchio": 61.0, "worker_cpu": 0.0}
    lines = bench.environment_lines({"api": api, "make": {**cases, "worker_cpu": 0.0}})
    rows = {line.split("|")[1].strip(): line for line in lines if line.startswith("| ")}
    assert rows["tripteron/mujoco"].rstrip().endswith("| ok |")  # 1.18 <= 1.2
    assert rows["rps/pinocchio"].rstrip().endswith("| MISS |")  # 1.22 > 1.2
