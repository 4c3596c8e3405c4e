"""The two studies side by side (experiments.compare) on small hand-made results with known answers."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

from experiments.compare import main, side_by_side
from experiments.intervals import poisson_upper

IN_CLASS = {"figures": {"arm": {"paper": {"false_alarms": 2, "monitored_hours": 4.0, "detection_rate": 0.9}}}}
OUTSIDE = {
    "study": {"candidates": {"paper": {}, "tail": {}}},
    "matched": {
        "arm": {
            "all conditions": {
                "hours": {"paper": 10.0, "tail": 10.0},
                "roc": {
                    "paper": [{"margin": 1.0, "false_alarms_per_hour": 0.3, "detection_rate": 0.75}],
                    "tail": [{"margin": 2.0, "false_alarms_per_hour": 0.0, "detection_rate": 0.5}],
                },
            },
            "lugre": {
                "hours": {"paper": 2.0, "tail": 2.0},
                "roc": {"paper": [{"margin": 1.0, "false_alarms_per_hour": 0.0, "detection_rate": 1.0}], "tail": []},
            },
        }
    },
}


def test_each_condition_is_a_row_the_in_class_study_first_and_the_pool_last() -> None:
    text = side_by_side(IN_CLASS, OUTSIDE)
    rows = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert [r.split(" | ")[0] for r in rows] == ["| in class (default study)", "| lugre", "| all conditions"]
    # 2 false alarms in 4 h; 3 in 10 h (a rate of 0.3 over 10 h); a detector without its calibrated point: a dash
    assert f"0.50 / h (< {poisson_upper(2, 4.0):.2f}); 90.0 %" in rows[0] and rows[0].endswith("| - |")
    assert f"0.30 / h (< {poisson_upper(3, 10.0):.2f}); 75.0 %" in rows[2] and rows[2].endswith("| - |")
    assert f"0.00 / h (< {poisson_upper(0, 2.0):.2f}); 100.0 %" in rows[1]


def test_the_command_reads_gzipped_results_and_names_a_bad_file(tmp_path: Path, capsys) -> None:
    a, b = tmp_path / "a.json.gz", tmp_path / "b.json"
    a.write_bytes(gzip.compress(json.dumps(IN_CLASS).encode()))
    b.write_text(json.dumps(OUTSIDE))
    assert main([str(a), str(b)]) == 0 and "**arm**" in capsys.readouterr().out
    assert main([str(a), str(tmp_path / "missing.json")]) == 2
    assert "missing.json" in capsys.readouterr().err
