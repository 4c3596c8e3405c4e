"""The `mrr` command as a user runs it: a real process, exit codes, messages, files."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mrr_contract.config import load_detector_config
from mrr_contract.logs import read_residual_log

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "two_link_ramp_fault.csv.gz"


def mrr(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mrr_cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300, check=False
    )


@pytest.mark.parametrize(
    "command", [[], ["detect"], ["calibrate"], ["synth"], ["simulate"], ["reproduce"], ["excite"], ["identify"]]
)
def test_help_on_every_subcommand(command: list[str]) -> None:
    out = mrr(*command, "--help")
    assert out.returncode == 0
    assert "usage: mrr" in out.stdout


def test_detect_on_the_bundled_example(tmp_path: Path) -> None:
    out_csv = tmp_path / "res.csv"
    out = mrr("detect", "--samples", str(EXAMPLE), "--out", str(out_csv))
    assert out.returncode == 0, out.stderr
    assert "fault flagged on module(s) [1]" in out.stdout
    # what the fault is, in words: the example's 1 Nm/s ramp from 29 s, its onset before the flag
    line = next(x for x in out.stdout.splitlines() if x.startswith("module 1: "))
    assert line.startswith("module 1: primary; ramp since 28.99") and "(flagged at 29.088 s)" in line
    rate = float(re.search(r"rate ([-+.\d]+) Nm/s", line).group(1))  # type: ignore[union-attr]
    assert rate == pytest.approx(-1.0, rel=0.05)  # the example's ramp: -1 Nm/s
    res = read_residual_log(out_csv)
    assert res["fault"][res["module"] == 2].sum() == 0
    first = res["t"][(res["module"] == 1) & (res["fault"] == 1)].min()
    assert 29.0 < first < 29.3  # ramp of 1 Nm/s at t = 29 s


def test_detect_engines_and_parquet(tmp_path: Path) -> None:
    # a user's choice of engine and format: the same flags whichever, and the engine said on stderr
    pytest.importorskip("numba")
    pytest.importorskip("pyarrow")
    runs = {}
    for engine, out in (("python", "p.csv"), ("compiled", "c.csv"), ("auto", "a.parquet")):
        res = mrr("detect", "--samples", str(EXAMPLE), "--out", str(tmp_path / out), "--engine", engine)
        assert res.returncode == 0, res.stderr
        assert "fault flagged on module(s) [1]" in res.stdout
        assert ("python detector" if engine == "python" else "compiled detector") in res.stderr, res.stderr
        runs[out] = read_residual_log(tmp_path / out)
    assert (tmp_path / "p.csv").read_bytes() == (tmp_path / "c.csv").read_bytes()
    assert (runs["a.parquet"]["fault"] == runs["p.csv"]["fault"]).all()
    # a Parquet log goes in as well as a CSV one
    from mrr_contract.logs import read_sample_log, write_sample_log

    write_sample_log(tmp_path / "samples.parquet", read_sample_log(EXAMPLE))
    res = mrr("detect", "--samples", str(tmp_path / "samples.parquet"), "--out", str(tmp_path / "b.csv"))
    assert res.returncode == 0, res.stderr
    assert "fault flagged on module(s) [1]" in res.stdout


def test_detect_json_summary(tmp_path: Path) -> None:
    out = mrr("detect", "--samples", str(EXAMPLE), "--out", str(tmp_path / "r.csv"), "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert [s["module"] for s in summary] == [1, 2]
    assert summary[0]["first_fault_time"] > 29.0 and summary[1]["first_fault_time"] is None


def test_malformed_log_exits_2_and_writes_nothing(tmp_path: Path) -> None:
    log = tmp_path / "bad.csv"
    log.write_text("t,module,q,qd,tau_cmd,tau_s\n0,1,0,0,0,0\n0.001,1,0,oops,0,0\n")
    out_csv = tmp_path / "res.csv"
    out = mrr("detect", "--samples", str(log), "--out", str(out_csv))
    assert out.returncode == 2
    assert f"{log}:3: column 'qd': 'oops' is not a number" in out.stderr
    assert not out_csv.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["detect", "--samples", "nope.csv", "--out", "r.csv"], "nope.csv: cannot read"),
        (["detect", "--out", "r.csv"], "the following arguments are required: --samples"),
        (["calibrate", "--samples", "x.csv", "--out", "d.yaml", "--margin", "0.5"], "must be a finite number > 1"),
        (["calibrate", "--samples", "x.csv", "--out", "d.yaml", "--tail-hours", "0"], "--tail-hours"),
        (["calibrate", "--samples", "x.csv", "--out", "d.yaml", "--initial-scale", "1,2"], "has 2 numbers, expected 4"),
        (["calibrate", "--samples", "x.csv", "--out", "d.yaml", "--initial-spread", "1.5"], "at least 0 and below 1"),
        (["calibrate", "--samples", "x.csv", "--out", "d.yaml", "--initial-draws", "-2"], "an integer >= 0"),
        (["synth", "--out", "x.csv", "--fault", "boom:1:2:3"], "expected KIND:MODULE:ONSET:SIZE"),
        (["synth", "--out", "x.csv", "--fault", "ramp:7:2:3"], "names module 7"),
        (["synth", "--out", "x.csv", "--duration", "-1"], "must be a positive finite number"),
    ],
)
def test_bad_arguments_exit_2_naming_the_value(tmp_path: Path, args: list[str], message: str) -> None:
    out = mrr(*args, cwd=tmp_path)
    assert out.returncode == 2
    assert message in out.stderr, out.stderr


def test_bad_detector_file_exits_2_naming_file_and_field(tmp_path: Path) -> None:
    cfg = tmp_path / "det.yaml"
    cfg.write_text("defaults:\n  beta: -10\n")
    out = mrr("detect", "--samples", str(EXAMPLE), "--detector", str(cfg), "--out", str(tmp_path / "r.csv"))
    assert out.returncode == 2
    assert str(cfg) in out.stderr and "defaults.beta" in out.stderr and "greater than 0" in out.stderr


def test_synth_calibrate_detect_round_trip(tmp_path: Path) -> None:
    ff = tmp_path / "ff.csv"
    assert (
        mrr("synth", "--out", str(ff), "--duration", "40", "--seed", "3", "--velocity-noise", "0.001").returncode == 0
    )
    det = tmp_path / "det.yaml"
    out = mrr("calibrate", "--samples", str(ff), "--initial-scale", "1.3,0.7,1.3,0.7", "--out", str(det))
    assert out.returncode == 0, out.stderr
    assert "safety margin 1.5" in out.stdout
    text = det.read_text()
    assert text.startswith("# Detector settings calibrated by `mrr calibrate`")
    assert "Safety margin: rho_c = 1.5 x" in text
    cfg = load_detector_config(det)
    assert cfg.settings_for(1).rho_c is not None
    faulty = tmp_path / "faulty.csv"
    assert mrr("synth", "--out", str(faulty), "--seed", "4", "--fault", "ramp:2:29:1").returncode == 0
    out = mrr("detect", "--samples", str(faulty), "--detector", str(det), "--out", str(tmp_path / "r.csv"))
    assert out.returncode == 0, out.stderr
    assert "fault flagged on module(s) [2]" in out.stdout


def test_calibrate_with_a_tail_model_records_it_and_sets_rho_c_above_the_largest_error(tmp_path: Path) -> None:
    ff = tmp_path / "ff.csv"
    assert (
        mrr("synth", "--out", str(ff), "--duration", "60", "--seed", "3", "--velocity-noise", "0.001").returncode == 0
    )
    det, plain = tmp_path / "tail.yaml", tmp_path / "plain.yaml"
    out = mrr("calibrate", "--samples", str(ff), "--tail-hours", "1000", "--out", str(det))
    assert out.returncode == 0, out.stderr
    assert "rho_c for one false alarm in 1000 h per module (tail model)" in out.stdout
    assert "Tail model: rho_c = the level a 1-s maximum of |e| after t_c passes once in 1000 h" in det.read_text()
    assert mrr("calibrate", "--samples", str(ff), "--margin", "1.01", "--out", str(plain)).returncode == 0
    cfg, ref = load_detector_config(det), load_detector_config(plain)
    assert cfg.calibration is not None and cfg.calibration.tail_hours == 1000.0
    for mid, rec in cfg.calibration.modules.items():
        assert rec.gumbel is not None and rec.blocks is not None and rec.blocks >= 20
        # never below the largest |e| after t_c; t_c found as without the tail model
        rho_c = cfg.settings_for(mid).rho_c
        assert rho_c is not None and rho_c >= rec.e_after_tc
        assert cfg.settings_for(mid).t_c == ref.settings_for(mid).t_c


def test_calibrate_refuses_a_module_without_data_and_writes_nothing(tmp_path: Path) -> None:
    # a log with module 1 only: module 2 of the robot would otherwise keep stale t_c / rho_c
    log = tmp_path / "one.csv"
    log.write_text("t,module,q,qd,tau_cmd,tau_s\n" + "".join(f"{k * 1e-3},1,0,0.1,0.01,0.1\n" for k in range(50)))
    out = tmp_path / "det.yaml"
    out.write_text("keep me\n")
    res = mrr("calibrate", "--samples", str(log), "--out", str(out))
    assert res.returncode == 2
    assert "no fault-free data for module(s) [2]" in res.stderr
    assert out.read_text() == "keep me\n"


def test_calibrate_on_an_all_zero_log_is_a_clear_error(tmp_path: Path) -> None:
    log = tmp_path / "zero.csv"
    log.write_text(
        "t,module,q,qd,tau_cmd,tau_s\n" + "".join(f"{k * 1e-3},{m},0,0,0,0\n" for k in range(50) for m in (1, 2))
    )
    res = mrr("calibrate", "--samples", str(log), "--out", str(tmp_path / "d.yaml"))
    assert res.returncode == 2, res.stderr
    assert "module 1:" in res.stderr and "nothing to set rho_c on" in res.stderr
    assert not (tmp_path / "d.yaml").exists()


def test_detect_names_the_line_of_a_sample_beyond_range(tmp_path: Path) -> None:
    log = tmp_path / "big.csv"
    log.write_text("t,module,q,qd,tau_cmd,tau_s\n0,1,0,0.1,0.01,0.1\n0,2,0,0.1,0.01,0.1\n0.001,2,0,2e6,0.01,0.1\n")
    res = mrr("detect", "--samples", str(log), "--out", str(tmp_path / "r.csv"))
    assert res.returncode == 2
    assert f"{log}:4: module 2: column 'qd' is 2000000.0, beyond max_abs_input = 1e+06" in res.stderr


def test_out_that_is_a_folder_is_a_usage_error(tmp_path: Path) -> None:
    res = mrr("detect", "--samples", str(EXAMPLE), "--out", str(tmp_path))
    assert res.returncode == 2 and "is a folder" in res.stderr


def test_robot_name_is_checked_and_used_by_every_service() -> None:
    from mrr_cli.args import load_robot
    from mrr_cli.main import build_parser

    for cmd in (["agent", "--module", "1"], ["supervisor"], ["sim"], ["status"]):
        args = build_parser().parse_args([*cmd, "--robot-name", "lab_arm"])
        assert load_robot(args).name == "lab_arm", cmd
    out = mrr("status", "--robot-name", "lab arm")
    assert out.returncode == 2 and "argument --robot-name: 'lab arm': use letters" in out.stderr


def test_secure_config_writes_the_router_its_dictionary_and_one_client_file_per_user(tmp_path: Path) -> None:
    out = mrr("secure-config", "--modules", "1,2", "--out", str(tmp_path / "deploy"))
    assert out.returncode == 0, out.stderr
    names = sorted(p.name for p in (tmp_path / "deploy").iterdir())
    users = ["agent1", "agent2", "bus", "dashboard", "host", "module1", "module2", "operator", "ros2", "supervisor"]
    assert names == sorted(["credentials.txt", "router.json5", *[f"{u}.json5" for u in users]])
    passwords = dict(line.split(":", 1) for line in (tmp_path / "deploy" / "credentials.txt").read_text().splitlines())
    assert len(set(passwords.values())) == len(users)  # random, one each
    assert (tmp_path / "deploy" / "credentials.txt").stat().st_mode & 0o077 == 0  # not readable by others


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tls-dir", "certs"], "--endpoint 'tcp/127.0.0.1:7447'"),
        (["--robot-name", "bad name"], "argument --robot-name: 'bad name'"),
        (["--modules", "1,x"], "'1,x': expected module ids"),
        (["--modules", ""], "--modules: give at least one"),
        (["--endpoint", "tls/127.0.0.1:7447"], "a tls/ endpoint needs --tls-dir"),
    ],
)
def test_secure_config_bad_arguments_exit_2_naming_the_value(tmp_path: Path, args: list[str], message: str) -> None:
    out = mrr("secure-config", *args, "--out", str(tmp_path / "d"))
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert not (tmp_path / "d").exists()


def _synth(path: Path, seed: int, *extra: str) -> Path:
    out = mrr("synth", "--out", str(path), "--duration", "20", "--seed", str(seed), "--velocity-noise", "0.001", *extra)
    assert out.returncode == 0, out.stderr
    return path


def test_calibrate_keeps_the_last_log_out_and_reports_on_it(tmp_path: Path) -> None:
    logs = [_synth(tmp_path / f"ff{k}.csv", k) for k in (1, 2, 3)]
    det = tmp_path / "det.yaml"
    out = mrr("calibrate", *(a for p in logs for a in ("--samples", str(p))), "--out", str(det))
    assert out.returncode == 0, out.stderr
    assert "held out" in out.stdout and "max|e|/rho_c" in out.stdout
    text = det.read_text()
    assert "# Held out: 1 fault-free log(s) the calibration did not see" in text
    cfg = load_detector_config(det)
    assert cfg.calibration is not None and cfg.calibration.holdout_sources == [str(logs[2])]
    assert {m: r.runs for m, r in cfg.calibration.modules.items()} == {1: 2, 2: 2}
    for held in cfg.calibration.holdout.values():
        assert held.runs == 1 and held.false_alarms == 0 and 0.0 < held.margin_used < 1.0
    assert "held-out" not in out.stderr  # well within the threshold: no warning


def test_calibrate_warns_when_held_out_data_come_near_the_threshold(tmp_path: Path) -> None:
    on = [_synth(tmp_path / f"ff{k}.csv", k) for k in (1, 2)]
    # held out: a robot whose joint 2 has 20 % less viscous friction than its robot file says
    worn = tmp_path / "worn.yaml"
    text = (ROOT / "configs" / "robots" / "paper_two_link.yaml").read_text()
    assert "B: 0.1, Fc: 0.0124" in text
    worn.write_text(text.replace("B: 0.1, Fc: 0.0124", "B: 0.08, Fc: 0.0124"))
    held = _synth(tmp_path / "worn.csv", 9, "--robot", str(worn))
    det = tmp_path / "det.yaml"
    args = [a for p in on for a in ("--samples", str(p))]
    out = mrr("calibrate", *args, "--holdout-samples", str(held), "--out", str(det))
    assert out.returncode == 0, out.stderr
    assert "warning: module 2 on the held-out logs" in out.stderr and "module 1 on the held-out" not in out.stderr
    cfg = load_detector_config(det)
    assert cfg.calibration is not None
    assert cfg.calibration.holdout[2].margin_used >= 0.9 > cfg.calibration.holdout[1].margin_used
    assert {m: r.runs for m, r in cfg.calibration.modules.items()} == {1: 2, 2: 2}  # the held-out log was not used
    assert "#   module 2: " in det.read_text()


def test_calibrate_refuses_to_keep_every_log_out(tmp_path: Path) -> None:
    log = _synth(tmp_path / "ff.csv", 1)
    out = mrr("calibrate", "--samples", str(log), "--holdout", "1", "--out", str(tmp_path / "d.yaml"))
    assert out.returncode == 2 and "keeps all 1 log(s) out" in out.stderr
    assert not (tmp_path / "d.yaml").exists()


def test_the_momentum_observer_through_calibrate_and_detect(tmp_path: Path) -> None:
    logs = [_synth(tmp_path / f"ff{k}.csv", k, "--duration", "30") for k in (1, 2)]
    base = tmp_path / "momentum.yaml"
    base.write_text("defaults:\n  detector: momentum\n")
    det = tmp_path / "det.yaml"
    out = mrr(
        "calibrate", "--samples", str(logs[0]), "--samples", str(logs[1]), "--detector", str(base), "--out", str(det)
    )
    assert out.returncode == 0, out.stderr
    assert load_detector_config(det).settings_for(2).detector == "momentum"
    faulty = _synth(tmp_path / "faulty.csv", 5, "--duration", "32", "--fault", "ramp:2:29:1")
    res_csv = tmp_path / "r.csv"
    out = mrr("detect", "--samples", str(faulty), "--detector", str(det), "--out", str(res_csv))
    assert out.returncode == 0, out.stderr
    assert "fault flagged on module(s) [2]" in out.stdout
    res = read_residual_log(res_csv)
    first = res["t"][(res["module"] == 2) & (res["fault"] == 1)].min()
    assert 29.0 < first < 29.2  # the observer's first-order lag is 1/K_O = 0.1 s; the ramp needs a little to grow


def test_a_per_module_detector_kind_through_detect(tmp_path: Path) -> None:
    base = tmp_path / "fixed.yaml"
    base.write_text("defaults:\n  detector: fixed_model\n")
    logs = [_synth(tmp_path / f"ff{k}.csv", k) for k in (1, 2)]
    det = tmp_path / "det.yaml"
    out = mrr(
        "calibrate", "--samples", str(logs[0]), "--samples", str(logs[1]), "--detector", str(base), "--out", str(det)
    )
    assert out.returncode == 0, out.stderr
    faulty = _synth(tmp_path / "faulty.csv", 5, "--duration", "32", "--fault", "ramp:1:29:1")
    out = mrr("detect", "--samples", str(faulty), "--detector", str(det), "--out", str(tmp_path / "r.csv"), "--json")
    assert out.returncode == 0, out.stderr
    first = [s["first_fault_time"] for s in json.loads(out.stdout)]
    assert first[1] is None and 29.0 < first[0] < 29.1  # the robot file is the truth here: a tight threshold


def test_engine_compiled_without_numba_is_a_usage_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import argparse

    from module_agent import compiled
    from mrr_cli.args import UsageError
    from mrr_cli.offline import use_engine

    monkeypatch.setenv("MRR_ENGINE", "auto")  # restored after the test, whatever use_engine sets
    monkeypatch.setattr(compiled, "_kernels", lambda: None)
    with pytest.raises(UsageError, match=r"--engine compiled needs numba, which mrr-fdi depends on: pip install numba"):
        use_engine(argparse.Namespace(engine="compiled"))
    assert use_engine(argparse.Namespace(engine="auto")) == "python"
    assert use_engine(argparse.Namespace(engine="python")) == "python"


def test_detect_without_out_prints_the_summary_and_writes_nothing(tmp_path: Path) -> None:
    out = mrr("detect", "--samples", str(EXAMPLE), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert f"from {EXAMPLE}\n" in out.stdout and "->" not in out.stdout.splitlines()[0]
    assert "module 1: primary; ramp since 28.99" in out.stdout
    assert list(tmp_path.iterdir()) == []


def test_detect_gives_the_roles_the_supervisor_would_and_says_when_a_log_starts_late(tmp_path: Path) -> None:
    # the demo's scene: a ramp on module 1, and 0.15 s later a 30 ms jolt on module 2 (a stand-in for a neighbour's)
    log = tmp_path / "two.csv"
    jolt = ("--fault", "ramp:1:29:1.0", "--fault", "step:2:29.15:0.2:29.18")
    assert mrr("synth", "--out", str(log), "--seed", "3", "--velocity-noise", "0.001", *jolt).returncode == 0
    whole = mrr("detect", "--samples", str(log), "--json")
    summary = {s["module"]: s for s in json.loads(whole.stdout)}
    assert summary[1]["consequential_of"] is None and summary[2]["consequential_of"] == 1
    assert summary[2]["diagnosis_note"] == ""
    # the same motion recorded from 26 s on: the same flags and roles, and the summary says the diagnosis looks
    # back past the recording's start
    lines = log.read_text().splitlines(keepends=True)
    body = [x for x in lines if x[:1].isdigit()]
    (tmp_path / "late.csv").write_text(
        "".join([x for x in lines if not x[:1].isdigit()] + [x for x in body if float(x.split(",")[0]) >= 26.0])
    )
    late = mrr("detect", "--samples", str(tmp_path / "late.csv"))
    assert late.returncode == 0, late.stderr
    assert re.search(r"^module 2: consequential of module 1; .*\(flagged at 29\.168 s\)$", late.stdout, re.M)
    assert late.stdout.count("  note: the samples start 3.") == 2, late.stdout


def test_a_message_column_is_left_aligned_and_wraps_under_itself(capsys: pytest.CaptureFixture[str]) -> None:
    from mrr_cli.args import print_table

    rows = [[1, "ERROR", "ramp since 28.996 s, zeta about -1.08 Nm (flagged at 29.088 s)"], [2, "OK", "monitoring"]]
    print_table(["module", "level", "message"], rows, text_last=True, width=50)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "module  level  message"
    assert lines[1] == "     1  ERROR  ramp since 28.996 s, zeta about"
    # the rest of the message under its column, within the width
    assert all(x.startswith(" " * 15) and len(x) <= 50 for x in lines[2:-1])
    assert " ".join(x.strip() for x in lines[1:-1]).endswith("(flagged at 29.088 s)")
    assert lines[-1] == "     2     OK  monitoring"  # a short one unpadded: no trailing spaces
    # piped (no width): one line per row, as scripts grep it
    print_table(["module", "level", "message"], rows, text_last=True)
    assert len(capsys.readouterr().out.splitlines()) == 3
