"""Which attribution rule: the design behind ``supervisor.attribution``'s onset condition (issue 21, item 4).

Run records (a study's ``runs.jsonl``, or the records scripts/design_onset_support.py writes) attributed again
from the alarms they hold under three rules, each robot's single-fault and two-fault runs apart: the rule before
issue 21 (``AttributionRule(own_onset=False)``), the onset interval's transitions alone (an interval unbounded
below meeting every transition), and the rule as it ships (an interval unbounded below meeting none). Per
group: primary recall (truly faulty modules reported primary), consequential precision (modules reported
consequential that are healthy) and the healthy modules reported primary::

    python scripts/design_attribution.py out/design/onset_support_paper_two_link_50.json
"""

from __future__ import annotations

import argparse
import collections
import json
import math
from pathlib import Path
from typing import Any

from experiments.diagnosis import _Diagnosed
from supervisor import attribution

RULES = ("before", "transitions", "as shipped")


def _records(path: Path) -> list[dict[str, Any]]:
    text = path.read_text()
    return json.loads(text) if path.suffix == ".json" else [json.loads(line) for line in text.splitlines()]


def _chains(records: list[dict[str, Any]]) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for r in records:
        for det in r["detectors"].values():
            out.setdefault(r["robot"], sorted(int(m) for m in det["modules"]))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("records", type=Path, help="runs.jsonl, or a .json list of run records")
    records = _records(p.parse_args().records)
    chains = _chains(records)
    shipped = attribution._meets_transition

    def unbounded_meets_all(j: Any, i: Any, rule: Any) -> bool:
        if j.onset_interval() is not None and j.onset_interval()[0] == -math.inf:
            return True
        return shipped(j, i, rule)

    for name in RULES:
        rule = attribution.AttributionRule(own_onset=name != "before")
        attribution._meets_transition = unbounded_meets_all if name == "transitions" else shipped
        counts: dict[tuple[str, str], collections.Counter[str]] = collections.defaultdict(collections.Counter)
        for r in records:
            if r.get("diverged") or r["fault"] is None:
                continue
            faulty = {r["fault"]["module"]} | ({r["second"]["module"]} if r.get("second") else set())
            c = counts[(r["robot"], "two faults" if r.get("second") else "one fault")]
            for det in r["detectors"].values():
                diag = det.get("diagnosis")
                if diag is None:
                    continue
                alarms = [
                    rule.alarm(m, e["detected"], _Diagnosed(e) if "kind" in e else None, e.get("longest_flag", 0.0))
                    for m in chains[r["robot"]]
                    if (e := diag.get(str(m))) is not None and "detected" in e
                ]
                for mid, of in attribution.attribute(alarms, rule, chains[r["robot"]]).items():
                    c["faulty"] += mid in faulty
                    c["faulty primary"] += mid in faulty and of is None
                    c["consequential"] += of is not None
                    c["consequential right"] += of is not None and mid not in faulty
                    c["healthy primary"] += mid not in faulty and of is None
        attribution._meets_transition = shipped
        print(f"{name}:")
        for (robot, group), c in sorted(counts.items()):
            recall = c["faulty primary"] / c["faulty"] if c["faulty"] else math.nan
            precision = c["consequential right"] / c["consequential"] if c["consequential"] else math.nan
            print(
                f"  {robot:22s} {group:10s} primary recall {recall:6.1%} ({c['faulty primary']}/{c['faulty']}), "
                f"consequential precision {precision:6.1%} ({c['consequential right']}/{c['consequential']}), "
                f"healthy primary {c['healthy primary']}"
            )


if __name__ == "__main__":
    main()
