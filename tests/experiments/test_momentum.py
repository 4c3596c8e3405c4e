"""The chain's generalized momentum observer: each channel a first-order filter of the torque the model leaves out."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.momentum import momentum_residuals, momentum_rows
from mrr_contract.config import DetectorConfig, DetectorSettings, load_robot_config
from mrr_contract.errors import LogFormatError
from mrr_contract.logs import SampleLog
from mrr_contract.scenario import FaultConfig, NoiseConfig, ScenarioConfig
from sim_bus.simulate import simulate

ZETA, T_F, K_O = 0.02, 1.0, 10.0  # a bias on joint 2 [Nm] from [s]; the observer's gain [1/s]
OBSERVER = DetectorConfig(
    defaults=DetectorSettings(detector="momentum", observer_gain=K_O, threshold="fixed", t_c=0.0, rho_c=0.005)
)


@pytest.fixture(scope="module")
def bias_run():
    sc = ScenarioConfig(
        duration=3.0,
        noise=NoiseConfig(velocity=0.0, torque=0.0),
        faults=[FaultConfig(module=2, kind="bias", onset=T_F, size=ZETA)],
    )
    return simulate(sc, load_robot_config())


def test_a_step_fault_is_followed_at_the_observers_pole(bias_run) -> None:
    # r_dot = K_O (tau_ext - r): e on joint 2 follows ZETA (1 - exp(-K_O (t - T_F))). The plant's joints are
    # elastic (the observer takes them rigid) and coupled: measured, 5 % of ZETA on joint 2, 13 % on joint 1
    res = momentum_residuals(bias_run.log, load_robot_config(), OBSERVER)
    t, e2 = res[2]
    want = np.where(t >= T_F, ZETA * (1.0 - np.exp(-K_O * (t - T_F))), 0.0)
    np.testing.assert_allclose(e2, want, atol=0.1 * ZETA)
    _, e1 = res[1]
    assert np.max(np.abs(e1)) < 0.2 * ZETA


def test_its_rows_flag_the_faulty_module_only(bias_run) -> None:
    rows, summaries = momentum_rows(bias_run.log, load_robot_config(), OBSERVER)
    assert len(rows) == len(bias_run.log) and [r[1] for r in rows[:4]] == [1, 2, 1, 2]  # the log's order
    by_module = {s.module: s for s in summaries}
    assert by_module[1].first_fault_time is None
    first = by_module[2].first_fault_time
    # rho_c = 0.25 ZETA: crossed after -ln(0.75) / K_O = 29 ms
    assert first is not None and T_F < first < T_F + 0.06


def test_it_needs_every_module_at_the_same_instants(bias_run) -> None:
    log = bias_run.log
    keep = np.ones(len(log), dtype=bool)
    keep[1] = False  # one sample of module 2 missing
    short = SampleLog(
        log.path, log.t[keep], log.module[keep], log.q[keep], log.qd[keep], log.tau_cmd[keep], log.tau_s[keep]
    )
    with pytest.raises(LogFormatError, match="every module at every instant"):
        momentum_residuals(short, load_robot_config(), OBSERVER)


def test_the_observer_over_many_runs_is_the_observer_over_each(bias_run) -> None:
    from experiments.momentum import observer_friction, observer_residuals
    from mrr_contract.config import default_config_path
    from sim_bus.chain import build_chain

    # the spatial chain's axes are not parallel: its rotors' geometry changes with q, per run
    for robot in (load_robot_config(), load_robot_config(default_config_path("robots/spatial_chain_gravity.yaml"))):
        logs = [simulate(ScenarioConfig(duration=0.5, seed=s), robot).log for s in (1, 2)]
        ids = [m.id for m in robot.modules]
        cols = {
            name: np.stack([np.column_stack([getattr(lg, name)[lg.rows_of(m)] for m in ids]) for lg in logs], axis=1)
            for name in ("q", "qd", "tau_cmd", "tau_s")
        }
        t = logs[0].t[logs[0].rows_of(ids[0])]
        e = observer_residuals(
            build_chain(robot), observer_friction(robot, OBSERVER), K_O, t[:, None, None], *cols.values()
        )
        for r, lg in enumerate(logs):
            one = momentum_residuals(lg, robot, OBSERVER)
            for j, m in enumerate(ids):
                np.testing.assert_allclose(e[:, r, j], one[m][1], rtol=0, atol=1e-12)
