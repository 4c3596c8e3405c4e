"""`mrr excite` and `mrr identify` as a user runs them, and what the identified robot file gives the detector."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from module_agent.commissioning import signals_of
from module_agent.factory import detector_params
from mrr_contract.config import DetectorSettings, load_robot_config
from mrr_contract.errors import ConfigError
from mrr_contract.logs import SampleLog, read_sample_log, write_sample_log
from mrr_contract.scenario import load_scenario
from sim_bus.prescribed import PrescribedMotion, synthesize_robot_log


def mrr(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mrr_cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600, check=False
    )


def test_excite_writes_a_trajectory_and_a_scenario_within_the_limits(tmp_path: Path) -> None:
    out = mrr(
        "excite", "--out", str(tmp_path / "ex.csv"), "--scenario", str(tmp_path / "ex.yaml"), "--duration", "20",
        "--period", "10", "--harmonics", "3", "--max-velocity", "1.5", "--rate", "200", "--quiet",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "2 periods" in out.stdout and "condition" in out.stdout
    lines = [x for x in (tmp_path / "ex.csv").read_text().splitlines() if not x.startswith("#")]
    names = lines[0].split(",")
    assert names == ["t", "q_1", "qd_1", "qdd_1", "q_2", "qd_2", "qdd_2"]
    values = np.array([[float(v) for v in x.split(",")] for x in lines[1:]])
    data = {name: values[:, k] for k, name in enumerate(names)}
    assert data["t"].size == 4001 and np.abs(data["qd_1"]).max() <= 1.5 + 1e-6
    assert data["qd_1"][0] == pytest.approx(0.0, abs=1e-9)  # from rest
    sc = load_scenario(tmp_path / "ex.yaml")
    assert sc.duration == 20.0 and set(sc.trajectories) == {1, 2}
    # the scenario's sums of sines are the CSV's motion
    tr = sc.trajectories[1]
    t = data["t"]
    q = tr.offset + sum(
        A * np.sin(w * t + p) for A, w, p in zip(tr.amplitudes, tr.frequencies, tr.phases or [], strict=True)
    )
    np.testing.assert_allclose(q, data["q_1"], atol=1e-7)


def test_excite_refuses_a_duration_shorter_than_a_period(tmp_path: Path) -> None:
    out = mrr("excite", "--out", str(tmp_path / "ex.csv"), "--duration", "5", "--period", "10")
    assert out.returncode == 2 and "shorter than one --period" in out.stderr


def prescribed(path: Path, seed: int, duration: float) -> None:
    log = synthesize_robot_log(
        load_robot_config(), PrescribedMotion(duration=duration, velocity_noise=1e-3, torque_noise=1e-3, seed=seed)
    )
    write_sample_log(path, log)


@pytest.mark.slow
def test_identify_writes_a_robot_file_with_standard_errors_and_a_validation(tmp_path: Path) -> None:
    prescribed(tmp_path / "a.csv", 1, 30.0)
    prescribed(tmp_path / "b.csv", 2, 15.0)
    out = mrr(
        "identify", "--samples", str(tmp_path / "a.csv"), "--samples", str(tmp_path / "b.csv"),
        "--out", str(tmp_path / "robot.yaml"),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "validation on" in out.stdout and "95 % interval" in out.stdout
    robot = load_robot_config(tmp_path / "robot.yaml")
    nominal = load_robot_config()
    for m, ref in zip(robot.modules, nominal.modules, strict=True):
        rec = m.identification
        assert rec is not None and rec.sources == [str(tmp_path / "a.csv")]
        assert rec.validation_sources == [str(tmp_path / "b.csv")] and rec.validation is not None
        assert rec.structural == rec.validation.p999 > 0.0
        assert set(rec.std_error) == {"rotor_inertia", "B", "Fc", "Fs", "Ftau", "g1", "g2"}
        # the prescribed log is the robot file's own model: the values come back (its command is not held, which
        # reads as inertia: the rotor inertia within 5 %)
        assert m.friction.B == pytest.approx(ref.friction.B, rel=0.01)
        assert m.friction.Fc == pytest.approx(ref.friction.Fc, rel=0.02)
        assert m.rotor_inertia == pytest.approx(ref.rotor_inertia, rel=0.05)
        assert rec.previous["B"] == ref.friction.B
    # the bounded detector takes k standard errors per parameter and the structural term from it
    settings = DetectorSettings(detector="bounded", uncertainty_sigmas=3.0, threshold="fixed", rho_c=1e-3, t_c=0.0)
    m = robot.modules[0]
    rec = m.identification
    assert rec is not None
    p = detector_params(settings.model_copy(update={"theta_hat0_scale": [1.0, 1.0, 1.0, 1.0]}), m)
    assert p.bounded and p.bound_offset == rec.structural
    assert p.bound_weights == pytest.approx(tuple(3.0 * rec.std_error[k] for k in ("B", "Fc", "Fs", "Ftau")))


def test_the_bound_from_an_identification_needs_one() -> None:
    settings = DetectorSettings(detector="bounded", uncertainty_sigmas=3.0, threshold="fixed", rho_c=1e-3, t_c=0.0)
    with pytest.raises(ConfigError, match="uncertainty_sigmas"):
        detector_params(settings, load_robot_config().modules[0])


def test_identify_names_a_module_with_no_samples(tmp_path: Path) -> None:
    prescribed(tmp_path / "a.csv", 1, 2.0)
    out = mrr("identify", "--samples", str(tmp_path / "a.csv"), "--modules", "3", "--out", str(tmp_path / "r.yaml"))
    assert out.returncode == 2 and "no module 3" in out.stderr


def test_a_log_with_a_gap_is_split_into_stretches() -> None:
    t = np.concatenate([np.arange(100) * 1e-3, 5.0 + np.arange(100) * 1e-3])
    n = t.size
    log = SampleLog("<gap>", t, np.ones(n, dtype=np.int64), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))
    parts = signals_of(log, 1)
    assert [p.t.size for p in parts] == [100, 100] and "stretch 2" in parts[1].source
    assert signals_of(log, 2) == []


@pytest.mark.slow
def test_commissioning_in_one_line_on_the_simulated_robot(tmp_path: Path) -> None:
    """excite -> simulate -> identify on the simulated arm, as the README's worked example does."""
    ex = mrr(
        "excite", "--out", str(tmp_path / "ex.csv"), "--scenario", str(tmp_path / "ex.yaml"), "--duration", "40",
        "--quiet",
    )  # fmt: skip
    assert ex.returncode == 0, ex.stderr
    for seed, dur in (("1", "40"), ("2", "20")):
        sim = mrr(
            "simulate", "--scenario", str(tmp_path / "ex.yaml"), "--out", str(tmp_path / f"run{seed}.csv"),
            "--seed", seed, "--duration", dur, "--quiet",
        )  # fmt: skip
        assert sim.returncode == 0, sim.stderr
    out = mrr(
        "identify", "--samples", str(tmp_path / "run1.csv"), "--samples", str(tmp_path / "run2.csv"),
        "--out", str(tmp_path / "robot.yaml"),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    robot, nominal = load_robot_config(tmp_path / "robot.yaml"), load_robot_config()
    for m, ref in zip(robot.modules, nominal.modules, strict=True):
        assert m.friction.B == pytest.approx(ref.friction.B, rel=0.05)
        assert m.friction.Fc == pytest.approx(ref.friction.Fc, rel=0.05)
        assert m.friction.Fs == pytest.approx(ref.friction.Fs, rel=0.2)
        assert m.friction.Ftau == pytest.approx(ref.friction.Ftau, rel=0.2)
    assert len(read_sample_log(tmp_path / "run2.csv")) == 2 * 20001
