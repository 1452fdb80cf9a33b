"""Tests of apfsa_mj.experiments.robustness: APF-SA stays collision-free under gusts, noise
and a weak motor; the conditions, the sweep's runs, its table, resuming and signals."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from apfsa_mj.cli import main
from apfsa_mj.experiments.robustness import (
    RobustnessConfig,
    conditions,
    disturbances_for,
    prepare_robustness,
    run_robustness,
)
from apfsa_mj.scenarios import get_scene
from apfsa_mj.scene.disturbances import (
    DRYDEN_INTENSITIES,
    Disturbances,
    DrydenConfig,
    MotorFault,
    SensorNoiseConfig,
    WindConfig,
)

PAPER_AND_FORESTS = ("paper-local-minimum", "paper-unreachable-target", "paper-complex",
                     "forest:0-9")


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_apfsa_stays_collision_free_in_gusts_with_noise_and_a_weak_motor(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = RobustnessConfig(
        scenarios=PAPER_AND_FORESTS, planners=("apfsa",), runs=2, jobs=2,
        wind_levels=(), noise_levels=(), motor_levels=(), combined=True,
        combined_gust=3.0, combined_noise=0.05, combined_motor=0.7,
    )  # fmt: skip
    plan = prepare_robustness(config, tmp_path / "sweep")
    assert [c.key for c in plan.conditions] == ["combined"]
    scene = plan.bench.scenes["paper-complex@combined"]
    assert scene.disturbances == Disturbances(
        wind=WindConfig(gust=3.0), noise=SensorNoiseConfig(position=0.05),
        motor_faults=(MotorFault(0, 0.7),),
    )  # fmt: skip
    outcome = run_robustness(plan)
    rows = read_csv(tmp_path / "sweep" / "runs.csv")
    assert len(rows) == 13 * 2 and all(r["flown"] == "1" for r in rows)
    assert all(r["end_reason"].startswith("guide: ") for r in rows)
    free = sum(r["collided"] == "0" for r in rows)
    reached = sum(r["reached"] == "1" for r in rows)
    rate = free / len(rows)
    report = (f"APF-SA in gusts of 3 m/s, 5 cm position noise, motor 0 at 70 %: collision-free "
              f"{free}/{len(rows)} = {100 * rate:.0f} %, reached {reached}/{len(rows)} "
              "(3 paper scenarios + forest:0..9, seeds 0-1)")
    with capsys.disabled():
        print(f"\n{report}")
    assert rate >= 0.95, report
    (entry,) = outcome.table
    assert (entry["runs"], entry["collision_free"], entry["successes"]) == (26, free, reached)


def test_conditions_and_their_disturbances() -> None:
    config = RobustnessConfig(wind_levels=(0.0, 4.0), noise_levels=(0.1,), motor_levels=(1.0,
                              0.6), gust_ratio=0.5, faulty_motor=2)
    conds = {c.key: c for c in conditions(config)}
    assert list(conds) == ["nominal", "wind=4", "noise=0.1", "motor=0.6", "combined"]
    scene = get_scene("paper-local-minimum")  # start-goal along +x: the crosswind is +y
    wind = disturbances_for(scene, conds["wind=4"], config).wind
    assert wind.mean == pytest.approx((0.0, 4.0, 0.0)) and wind.gust == 2.0
    noise = disturbances_for(scene, conds["noise=0.1"], config).noise
    assert (noise.position, noise.velocity, noise.attitude) == pytest.approx((0.1, 0.1, 0.01))
    motor = disturbances_for(scene, conds["motor=0.6"], config)
    assert motor.motor_faults == (MotorFault(2, 0.6),)
    assert not disturbances_for(scene, conds["nominal"], config).active


def test_a_sweep_is_a_flown_bench_with_one_scene_per_condition(tmp_path: Path) -> None:
    config = RobustnessConfig(scenarios=("paper-local-minimum",), planners=("apfsa", "astar"),
                              runs=2, wind_levels=(0.0, 3.0), noise_levels=(),
                              motor_levels=(0.5,), combined=False)  # fmt: skip
    plan = prepare_robustness(config, tmp_path / "sweep")
    assert not (tmp_path / "sweep").exists()  # preparing writes nothing
    labels = ["paper-local-minimum@nominal", "paper-local-minimum@wind=3",
              "paper-local-minimum@motor=0.5"]  # fmt: skip
    assert list(plan.bench.scenarios) == labels
    assert plan.origin[labels[1]] == ("paper-local-minimum", "wind=3")
    assert plan.bench.slugs[labels[1]] == "paper-local-minimum_wind_3"
    assert [t.key[:3] for t in plan.bench.tasks] == [
        (label, p, k) for label in labels for p in ("apfsa", "astar") for k in range(2)
    ]
    assert all(t.fly and t.fly_mode == "auto" and not t.representative
               for t in plan.bench.tasks)  # fmt: skip
    # Every condition is its own configuration (the hash covers the disturbances).
    hashes = {plan.bench.hashes[label]["apfsa"] for label in labels}
    assert len(hashes) == len(labels)
    assert not plan.bench.scenes[labels[0]].disturbances.active
    assert plan.bench.scenes[labels[2]].disturbances.motor_faults == (MotorFault(0, 0.5),)


SWEEP = [
    "robustness", "--scenarios", "paper-local-minimum,paper-unreachable-target",
    "--planners", "apfsa,apf", "--runs", "1", "--jobs", "2", "--wind", "0,6",
    "--noise", "0.1", "--motor", "0.7", "--no-combined", "--quiet",
]  # fmt: skip
SWEEP_RUNS = 2 * 4 * 2  # scenarios x conditions (nominal, wind 6, noise 0.1, motor 0.7) x planners


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("robustness") / "sweep"
    assert main([*SWEEP, "--out", str(out)]) == 0
    return out


def test_table_is_what_runs_csv_says(swept: Path) -> None:
    runs = read_csv(swept / "runs.csv")
    assert len(runs) == SWEEP_RUNS
    table = read_csv(swept / "robustness.csv")
    # Only the wind levels include the nominal condition (0 m/s); --noise and --motor
    # give only a disturbed level each.
    assert [(r["factor"], r["level"]) for r in table[::2]] == [
        ("wind", "0"), ("wind", "6"), ("noise", "0.1"), ("motor", "0.7")]
    assert [r["planner"] for r in table[:2]] == ["apfsa", "apf"]
    key = {"wind,0": "nominal", "wind,6": "wind=6", "noise,0.1": "noise=0.1",
           "motor,0.7": "motor=0.7"}
    for row in table:
        cond = key[f"{row['factor']},{row['level']}"]
        group = [r for r in runs
                 if r["scenario"].endswith(f"@{cond}") and r["planner"] == row["planner"]]
        assert int(row["runs"]) == len(group) == 2
        assert int(row["successes"]) == sum(r["reached"] == "1" for r in group)
        assert int(row["collision_free"]) == sum(r["collided"] == "0" for r in group)
    md = (swept / "robustness.md").read_text()
    assert "| 6 |" in md and "of 2 |" in md and f"Runs: {SWEEP_RUNS} of {SWEEP_RUNS}" in md


def test_rerun_reuses_and_a_cut_runs_csv_resumes_to_the_same_table(
    swept: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "again"
    (out).mkdir()
    lines = (swept / "runs.csv").read_text().splitlines(keepends=True)
    (out / "runs.csv").write_text("".join(lines[:6]) + lines[6][:20])  # cut by a kill
    assert main([*SWEEP, "--out", str(out)]) == 0
    assert "robustness: 16 runs (11 new, 5 reused)" in capsys.readouterr().out
    assert (out / "robustness.csv").read_text() == (swept / "robustness.csv").read_text()
    assert main([*SWEEP, "--out", str(out)]) == 0
    assert "(0 new, 16 reused)" in capsys.readouterr().out


def test_sigterm_keeps_finished_runs_and_the_rerun_completes_the_same_table(
    swept: Path, tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "apfsa_mj", *SWEEP, "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    runs_csv = out / "runs.csv"
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and proc.poll() is None:
        if runs_csv.exists() and len(runs_csv.read_text().splitlines()) >= 3:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGTERM)  # the whole group, as a shell would stop a job
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert len(err.strip().splitlines()) == 1 and "SIGTERM" in err and "Traceback" not in err
    partial = read_csv(runs_csv)
    assert 2 <= len(partial) < SWEEP_RUNS
    table = read_csv(out / "robustness.csv")  # written for the finished runs
    assert sum(int(r["runs"]) for r in table) == len(partial)
    assert f"Runs: {len(partial)} of {SWEEP_RUNS}" in (out / "robustness.md").read_text()
    assert main([*SWEEP, "--out", str(out)]) == 0
    assert (out / "robustness.csv").read_text() == (swept / "robustness.csv").read_text()


# --- the vehicle factors: motor lag and Dryden turbulence ---------------------------------


def test_motor_lag_and_dryden_conditions_and_their_disturbances() -> None:
    config = RobustnessConfig(wind_levels=(), noise_levels=(), motor_levels=(), combined=False,
                              motor_lag_levels=(0.0, 0.02, 0.08),
                              dryden_levels=("light", "severe"))  # fmt: skip
    conds = {c.key: c for c in conditions(config)}
    assert list(conds) == ["nominal", "motor-lag=0.02", "motor-lag=0.08", "dryden=light",
                           "dryden=severe"]  # fmt: skip
    scene = get_scene("paper-local-minimum")
    lag = disturbances_for(scene, conds["motor-lag=0.08"], config)
    assert lag.motor_lag == 0.08 and not lag.wind.active
    severe = disturbances_for(scene, conds["dryden=severe"], config).wind
    assert severe.dryden == DrydenConfig(
        w20=DRYDEN_INTENSITIES["severe"],
        altitude=0.5 * (scene.start[2] + scene.goal[2]),
        airspeed=0.5 * (scene.speed.min + scene.speed.max),
    )
    assert severe.mean == (0.0, 0.0, 0.0) and severe.gust == 0.0
    assert conds["dryden=light"].description == "Dryden light turbulence (W20 7.7 m/s)"


def test_the_vehicle_factors_are_off_by_default_and_leave_the_manifest_as_it_was(
    tmp_path: Path,
) -> None:
    default = RobustnessConfig()
    assert default.motor_lag_levels == () and default.dryden_levels == ()
    assert all(c.factor not in ("motor-lag", "dryden") for c in conditions(default))
    from apfsa_mj.experiments.robustness import _manifest

    plan = prepare_robustness(
        RobustnessConfig(scenarios=("paper-local-minimum",), runs=1), tmp_path / "a"
    )
    assert "motor_lag_levels" not in _manifest(plan)["config"]
    used = prepare_robustness(
        RobustnessConfig(scenarios=("paper-local-minimum",), runs=1, motor_lag_levels=(0.05,)),
        tmp_path / "b",
    )
    assert _manifest(used)["config"]["motor_lag_levels"] == [0.05]


def test_a_vehicle_sweep_tables_lag_and_turbulence_after_the_nominal_runs(tmp_path: Path) -> None:
    out = tmp_path / "vehicle"
    assert main([
        "robustness", "--scenarios", "paper-unreachable-target", "--planners", "apfsa",
        "--runs", "1", "--jobs", "2", "--wind", "none", "--noise", "none", "--motor", "none",
        "--no-combined", "--motor-lag", "0,0.05", "--turbulence", "moderate", "--quiet",
        "--out", str(out),
    ]) == 0  # fmt: skip
    table = read_csv(out / "robustness.csv")
    assert [(r["factor"], r["level"], r["condition"]) for r in table] == [
        ("motor-lag", "0", "no disturbance"),
        ("motor-lag", "0.05", "motor lag 50 ms"),
        ("dryden", "0", "no disturbance"),
        ("dryden", f"{DRYDEN_INTENSITIES['moderate']:.6g}",
         "Dryden moderate turbulence (W20 15.4 m/s)"),
    ]  # fmt: skip
    assert all(r["runs"] == "1" and r["errors"] == "0" for r in table)
    md = (out / "robustness.md").read_text()
    assert "## Motor lag:" in md and "| 0.05 |" in md
    assert "## Dryden turbulence" in md and "| moderate |" in md and "| none |" in md
    runs = read_csv(out / "runs.csv")
    assert sorted(r["scenario"] for r in runs) == [
        "paper-unreachable-target@dryden=moderate", "paper-unreachable-target@motor-lag=0.05",
        "paper-unreachable-target@nominal",
    ]  # fmt: skip
