"""Detection and calibration over two-link sample logs, as `mrr detect` / `mrr calibrate` run them."""

from __future__ import annotations

import gzip
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from module_agent.offline import calibrate_logs, calibrate_runs, detect_log, detect_log_to_csv
from mrr_contract.config import (
    DetectorConfig,
    RobotConfig,
    default_config_path,
    load_detector_config,
    load_robot_config,
)
from mrr_contract.errors import ConfigError
from mrr_contract.logs import SampleLog, read_residual_log
from sim_bus.prescribed import AdditiveFault, PrescribedMotion, synthesize_robot_log

T_F = 29.0
NOISE: dict[str, Any] = {"velocity_noise": 1e-3, "torque_noise": 1e-3}


def synth(seed: int, *faults: AdditiveFault, duration: float = 32.0) -> SampleLog:
    return synthesize_robot_log(
        load_robot_config(), PrescribedMotion(duration=duration, faults=faults, seed=seed, **NOISE)
    )


@pytest.fixture(scope="module")
def robot() -> RobotConfig:
    return load_robot_config()


@pytest.fixture(params=["compiled", "python"])
def engine(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """The compiled detector (the default) and the pure one; spawned workers inherit the choice."""
    if request.param == "compiled":
        pytest.importorskip("numba")
    monkeypatch.setenv("MRR_ENGINE", str(request.param))
    return str(request.param)


@pytest.mark.parametrize(
    ("fault", "max_delay"),
    [
        # ramp of 1 Nm/s (the paper's theta_r = 1): zeta_f = 0.1 zeta passes rho_c ~ 7.5e-3 after ~0.15 s
        (AdditiveFault(module=1, kind="ramp", onset=T_F, size=1.0), 0.3),
        # step of 0.05 Nm on joint 2: closed-form delay -(1/beta) ln(1 - rho beta/(alpha zeta)) ~ 0.1 s
        (AdditiveFault(module=2, kind="step", onset=T_F, size=0.05), 0.2),
        # a negative step on joint 1: it must exceed rho_c beta / alpha ~ 0.075 Nm to be visible at all;
        # at 0.1 Nm the closed-form delay is -(1/10) ln(1 - 0.75) ~ 0.14 s
        (AdditiveFault(module=1, kind="step", onset=T_F, size=-0.1), 0.3),
    ],
)
def test_only_the_faulty_module_is_flagged(robot, fault: AdditiveFault, max_delay: float) -> None:
    log = synth(20 + fault.module, fault)
    _, summaries = detect_log(log, robot, load_detector_config(robot=robot))
    by_id = {s.module: s for s in summaries}
    faulty = by_id[fault.module]
    assert faulty.first_fault_time is not None
    assert T_F < faulty.first_fault_time < T_F + max_delay
    for s in summaries:
        if s.module != fault.module:
            assert s.first_fault_time is None, s


def test_fault_free_log_raises_no_flag(robot) -> None:
    # another noise realization than the calibration's, over a longer run than the paper's
    _, summaries = detect_log(synth(99, duration=60.0), robot, load_detector_config(robot=robot))
    assert all(s.first_fault_time is None for s in summaries)
    assert all(s.max_abs_e_monitoring < s.rho_c for s in summaries)
    assert all(s.max_threshold_used > 0.0 for s in summaries)


def test_the_share_of_the_threshold_used_counts_the_computed_bound(robot) -> None:
    # under eq (31) the threshold is rho_c + b(t): on the example log the shipped detector's |e| passes rho_c
    # long before its flag, and only the share of the whole threshold says how close it came
    from mrr_contract.logs import read_sample_log

    log = read_sample_log(Path(__file__).parents[2] / "examples" / "two_link_ramp_fault.csv.gz")
    cfg = load_detector_config(robot=robot)
    assert cfg.defaults.detector == "bounded"
    _, summaries = detect_log(log, robot, cfg)
    one = {s.module: s for s in summaries}[1]
    assert one.first_fault_time is not None
    assert one.max_abs_e_monitoring > one.rho_c  # |e| alone would say "above the threshold"
    assert one.max_threshold_used < 1.0  # it was not, until the flag
    # under the dead zone the threshold after t_c is rho_c itself: the share is max |e| / rho_c
    paper = load_detector_config(default_config_path("detectors/paper.yaml"), robot=robot)
    for s in detect_log(log, robot, paper)[1]:
        assert s.max_threshold_used == pytest.approx(s.max_abs_e_monitoring / s.rho_c, rel=1e-12)


def test_parallel_workers_write_the_same_file(tmp_path: Path, robot, engine: str) -> None:
    log = synth(5, AdditiveFault(module=1, kind="ramp", onset=T_F, size=1.0), duration=30.0)
    cfg = load_detector_config(robot=robot)
    one, two = tmp_path / "one.csv", tmp_path / "two.csv"
    s1 = detect_log_to_csv(log, robot, cfg, one, jobs=1)
    s2 = detect_log_to_csv(log, robot, cfg, two, jobs=2)
    assert one.read_bytes() == two.read_bytes()
    assert s1 == s2
    res = read_residual_log(one)
    # rows keep the input's order: interleaved modules, time order
    np.testing.assert_array_equal(res["module"], log.module)
    np.testing.assert_allclose(res["t"], log.t)


def test_residual_rows_match_the_detector(robot) -> None:
    log = synth(6, duration=2.0)
    rows, summaries = detect_log(log, robot, load_detector_config(robot=robot))
    e = np.array([r[2] for r in rows])
    tau_f, tau_f_hat = np.array([r[5] for r in rows]), np.array([r[6] for r in rows])
    np.testing.assert_array_equal(e, tau_f - tau_f_hat)  # eq (25), row by row
    assert [s.samples for s in summaries] == [2001, 2001]


def test_calibration_gives_a_working_detector(robot) -> None:
    base = load_detector_config(default_config_path("detectors/paper_settings.yaml"))
    cfg = calibrate_logs(
        [synth(31, duration=40.0)], robot, base, initial_scales=[(1.3, 0.7, 1.3, 0.7), (0.7, 1.3, 0.7, 1.3)]
    )
    assert cfg.calibration is not None and cfg.calibration.margin == 1.5
    assert sorted(cfg.calibration.modules) == [1, 2]
    for mid in (1, 2):
        s = cfg.settings_for(mid)
        rec = cfg.calibration.modules[mid]
        assert s.rho_c == pytest.approx(1.5 * rec.e_after_tc, rel=1e-3)
        assert s.rho_c is not None and s.t_c is not None
        assert s.rho_c >= 1.5 * rec.e_after_tc  # rounded up, never down
        assert s.t_c < T_F
    _, summaries = detect_log(synth(32, AdditiveFault(module=2, kind="ramp", onset=T_F, size=1.0)), robot, cfg)
    flagged = {s.module for s in summaries if s.first_fault_time is not None}
    assert flagged == {2}


def test_log_with_a_module_the_robot_lacks(robot) -> None:
    log = synth(7, duration=0.01)
    log3 = SampleLog(log.path, log.t, np.where(log.module == 2, 3, 1), log.q, log.qd, log.tau_cmd, log.tau_s)
    with pytest.raises(ConfigError, match=r"module\(s\) \[3\]"):
        detect_log(log3, robot, load_detector_config(robot=robot))


@pytest.mark.parametrize("out", ["r.csv", "r.parquet"])
@pytest.mark.parametrize("jobs", [1, 2])
def test_a_refused_sample_is_reported_with_its_line(tmp_path: Path, robot, jobs: int, engine: str, out: str) -> None:
    # settings that let qd = 1e200 through the range check: the detector refuses the sample (its state
    # would turn non-finite) and the error names the file's line, from a worker process too
    from mrr_contract.config import DetectorConfig
    from mrr_contract.errors import LogFormatError
    from mrr_contract.logs import read_sample_log

    base = load_detector_config(robot=robot)
    cfg = DetectorConfig(defaults=base.defaults.model_copy(update={"max_abs_input": 1e300}), modules=base.modules)
    path = tmp_path / "log.csv"
    rows = [f"{k * 1e-3},{m},0,0.1,0.01,0.1" for k in range(20) for m in (1, 2)]
    rows[27] = "0.013,2,0,1e200,1e200,1e200"
    path.write_text("# test\nt,module,q,qd,tau_cmd,tau_s\n" + "\n".join(rows) + "\n")
    if out.endswith(".parquet"):
        pytest.importorskip("pyarrow")
    with pytest.raises(LogFormatError) as info:
        detect_log_to_csv(read_sample_log(path), robot, cfg, tmp_path / out, jobs=jobs)
    assert info.value.line == 30 and "module 2" in info.value.reason and "non-finite" in info.value.reason
    assert not (tmp_path / out).exists()


def test_engines_and_formats_give_the_same_residuals(tmp_path: Path, robot, monkeypatch) -> None:
    # the compiled and the pure detector: the same CSV, byte for byte, and the same Parquet to 1e-12 (measured: bit
    # for bit); Parquet keeps every digit, the CSV 9 (15 for t), so the two formats agree to the CSV's rounding
    pytest.importorskip("numba")
    pytest.importorskip("pyarrow")
    log = synth(9, AdditiveFault(module=2, kind="step", onset=5.0, size=0.05), duration=6.0)
    cfg = load_detector_config(robot=robot)
    summaries = {}
    for engine in ("compiled", "python"):
        monkeypatch.setenv("MRR_ENGINE", engine)
        for suffix in (".csv", ".parquet"):
            summaries[engine, suffix] = detect_log_to_csv(log, robot, cfg, tmp_path / f"{engine}{suffix}", jobs=1)
    assert len({tuple(v) for v in summaries.values()}) == 1  # first fault, diagnosis, ... all equal
    assert summaries["python", ".csv"][1].first_fault_time is not None
    assert (tmp_path / "compiled.csv").read_bytes() == (tmp_path / "python.csv").read_bytes()
    fast, pure = read_residual_log(tmp_path / "compiled.parquet"), read_residual_log(tmp_path / "python.parquet")
    text = read_residual_log(tmp_path / "python.csv")
    for name in fast.columns:
        np.testing.assert_allclose(fast[name], pure[name], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(text[name], pure[name], rtol=1e-8, atol=1e-15)
    np.testing.assert_array_equal(pure["module"], log.module)


def test_a_gzip_residual_log_is_the_same_from_either_engine_and_from_run_to_run(
    tmp_path: Path, robot, monkeypatch
) -> None:
    # the compiled CSV writer goes through gzip for a .csv.gz name as Python's lines do: the same text; and a log
    # written twice is the same bytes (the header holds neither the temporary file's name nor a time)
    pytest.importorskip("numba")
    log = synth(10, duration=2.0)
    cfg = load_detector_config(robot=robot)
    for engine in ("compiled", "python"):
        monkeypatch.setenv("MRR_ENGINE", engine)
        for run in (1, 2):
            detect_log_to_csv(log, robot, cfg, tmp_path / f"{engine}{run}.csv.gz", ["a comment"], jobs=1)
        assert (tmp_path / f"{engine}1.csv.gz").read_bytes() == (tmp_path / f"{engine}2.csv.gz").read_bytes()
    texts = [gzip.decompress((tmp_path / f"{engine}1.csv.gz").read_bytes()) for engine in ("compiled", "python")]
    assert texts[0] == texts[1]
    assert texts[0].startswith(b"# a comment\nt,module,e,")
    np.testing.assert_array_equal(read_residual_log(tmp_path / "compiled1.csv.gz")["module"], log.module)


def test_drawn_initial_estimates_step_together_and_agree_with_one_by_one(robot, monkeypatch) -> None:
    # the calibration over many initial estimates steps them in the batch form (from BATCH_FROM runs on); forced
    # either way on the same runs, the two give the same residuals to rounding (1e-12 relative, as the core test)
    from module_agent import offline

    base = load_detector_config(default_config_path("detectors/paper_settings.yaml"))
    log = synth(33, duration=8.0)
    records = []
    for batch_from in (1, 10**6):
        monkeypatch.setattr(offline, "BATCH_FROM", batch_from)
        cfg = calibrate_logs([log], robot, base, initial_draws=3, seed=5)  # the base theta_hat(0) and 3 draws
        assert cfg.calibration is not None
        records.append(cfg.calibration.modules)
        assert cfg.calibration.sources[-1] == "theta_hat0_scale drawn 3 times uniformly in 1 +- 0.3, seed 5"
    batch, one_by_one = records
    for mid in (1, 2):
        a, b = batch[mid], one_by_one[mid]
        assert a.runs == b.runs == 4 and a.t_settle == b.t_settle
        for name in ("e_steady", "e_after_tc", "e_max"):
            assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-12)


@pytest.mark.parametrize(
    ("detector", "floor", "rho_c"),
    [
        # 1.5 x 0.4 mNm = 0.6 mNm, rounded up to 4 digits
        ("fixed_model", None, 0.0006001),  # each detector's own floor: none for fixed_model
        ("bounded", None, 0.001001),  # bounded's own: its epsilon, 1 mNm
        ("bounded", 0.0, 0.0006001),  # no floor for any: bounded's as the others'
        ("fixed_model", 0.002, 0.002001),  # the same floor for every detector
        ("bounded", 0.002, 0.002001),
    ],
)
def test_a_floor_on_rho_c_is_each_detectors_own_or_the_same_for_all(
    detector: str, floor: float | None, rho_c: float
) -> None:
    base = DetectorConfig.model_validate({"defaults": {"detector": detector, "threshold": "fixed"}})
    t = np.linspace(0.0, 10.0, 1001)
    runs = {1: [(t, np.full_like(t, 4e-4))]}  # |e| - b of 0.4 mNm throughout
    assert calibrate_runs(runs, base, ["hand-made"], floor=floor).settings_for(1).rho_c == pytest.approx(rho_c)
