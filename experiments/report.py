"""The study's report: ``report.md`` and its figures, from ``results.json`` (:mod:`experiments.study`).

Figures (PNG, in ``figures/``): the ROC of every detector per robot, detection against fault size
relative to the smallest detectable step, delay against size per fault kind, and the isolation
(confusion) matrices.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from .matched import POOLED

__all__ = ["write_report"]


def _f(x: float | None, digits: int = 3, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}g}{unit}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _took(results: dict[str, Any]) -> str:
    """How long the study took: this session's wall time, and what an earlier session did if it resumed."""
    took = f"{results['wall_seconds'] / 60:.1f} min on {results['jobs']} worker process(es)"
    resumed = results.get("resumed_runs", 0)
    if not resumed:
        return took
    return (
        f"{took} this session, which resumed {resumed} report runs done before "
        f"({results.get('worker_seconds', 0.0) / 60:.1f} worker-minutes in all)"
    )


def _table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> list[str]:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out


def write_report(results: dict[str, Any], out: Path, command: str, figures: bool = True) -> Path:
    """Write ``out/report.md`` (and ``out/figures/*.png`` with ``figures``); return the report's path."""
    study = results["study"]
    names = list(study["candidates"])
    figs = results["figures"]
    lines = [
        f"# Evaluation study {study['name']!r}, seed {results['seed']}",
        "",
        f"Command: `{command}`. Runs: {results['runs']['calibration']} calibration, "
        f"{results['runs']['fault_free']} fault-free and {results['runs']['fault']} fault runs"
        + (f", {results['runs']['two_faults']} runs with two faults" if results["runs"].get("two_faults") else "")
        + (
            f", and {results['runs']['commissioning']} commissioning runs (excitation and validation)"
            if results["runs"].get("commissioning")
            else ""
        )
        + f" ({results['simulated_seconds'] / 3600:.2f} h simulated) in {_took(results)}. Every report run's motion, "
        "payload, model error and noise were drawn apart from the calibration runs' (`draw.json` holds them all). "
        "The paper gives no such study: the "
        "plant, motions, noise, payloads, model errors and fault sizes are this project's own "
        f"(study `{results['study']['name']}`).",
        "",
    ]
    if results["runs"]["diverged"]:
        lines += [f"Runs whose plant diverged (left out): {', '.join(results['runs']['diverged'])}.", ""]
    rec = results.get("recommended") or {}
    if rec:
        lines += [
            "Best per-module detector on each robot's held-out runs (no false alarm first, then the fewest faults "
            "missed above the smallest detectable step, then the most detected, then the shortest p95 delay; the "
            "momentum observer needs every "
            "module and is the reference, not a candidate):",
            "",
        ]
        lines += [
            f"- {robot}: **{r['name']}** ({'meets' if r['meets_target'] else 'does not meet'} the target of no false "
            f"alarm and no missed fault above the smallest detectable step; ranking {', '.join(r['ranking'])})"
            for robot, r in rec.items()
        ]
        lines.append("")
    lines += _shipping_section(results.get("shipping") or {})
    lines += ["## Detectors side by side", ""]
    headers = [
        "robot",
        "detector",
        "false alarms / h",
        "fault-free runs alarmed",
        "max margin used",
        "detected",
        "missed above min. step",
        "delay p50 / p95 / max [s]",
        "neighbour flags",
        "flags after a fault ends",
    ]
    rows = []
    for robot, by in figs.items():
        for name in names:
            f = by.get(name)
            if f is None:
                continue
            above = f["above_min_step"]
            rows.append(
                [
                    robot,
                    name,
                    f"{f['false_alarms_per_hour']:.2f} ({f['false_alarms']} in {f['monitored_hours']:.2f} h)",
                    f"{f['fault_free_runs_alarmed']} / {f['fault_free_runs']}",
                    _f(f["peak_margin_used"]),
                    f"{_pct(f['detection_rate'])} of {f['fault_runs']}"
                    + (f" ({early} before t_c)" if (early := f.get("fault_runs_onset_before_t_c")) else ""),
                    f"{above['missed']} / {above['runs']}",
                    f"{_f(f['delay_p50'])} / {_f(f['delay_p95'])} / {_f(f['delay_max'])}",
                    _pct(f["neighbour_flag_rate"]),
                    _pct(f["after_end_flag_rate"]),
                ]
            )
    lines += _table(headers, rows)
    lines += [
        "",
        "False alarms: flags raised before any fault, per hour of the robot's monitoring (every module watched, "
        "after its t_c). Max margin used: the largest (|e| - b) / rho_c before any fault (above 1: a false alarm). "
        "Detected: the faulty module flagged between the onset and the fault's end + 0.5 s, among the fault runs "
        "whose fault changed the actuator's output. Min. step: rho_c beta / alpha (rho_c for the momentum "
        "observer; rho_c + b, b's mean over the fault's first second, for eq (31)'s bound), against the fault's "
        "mean |output error| over its first second. Neighbour flags: another module "
        "flagged in that window. Flags after a fault ends: any module flagged later, among the faults that end.",
        "",
    ]
    for robot, by in figs.items():
        lines += [f"## {robot}", "", "### Delay [s] per fault kind and size (p50 / p95 / max; missed of runs)", ""]
        kinds = sorted({(k["kind"], k["size"]) for f in by.values() for k in f["by_kind_and_size"]})
        headers = ["kind", "size", *names]
        rows = []
        for kind, size in kinds:
            row: list[object] = [kind, _f(size)]
            for name in names:
                cell = next(
                    (k for k in by.get(name, {}).get("by_kind_and_size", []) if (k["kind"], k["size"]) == (kind, size)),
                    None,
                )
                row.append(
                    "-"
                    if cell is None
                    else f"{_f(cell['delay_p50'])} / {_f(cell['delay_p95'])} / {_f(cell['delay_max'])}; "
                    f"{cell['missed']} of {cell['runs']}"
                )
            rows.append(row)
        lines += _table(headers, rows)
        lines += [
            "",
            "Sizes: ramp [tau_ref/s], saturation and bias [tau_ref], gain_loss the gain; tau_ref per module: "
            + "; ".join(
                (f"{unit}: " if unit != robot else "") + ", ".join(f"{m}: {v:.3g} Nm" for m, v in c["tau_ref"].items())
                for unit, c in _units(results, robot)
            )
            + ".",
            "",
            "### ROC: detection rate / false alarms per hour as the threshold is scaled",
            "",
        ]
        margins = study["margins"]
        headers = ["rho_c x", *names]
        rows = []
        for g, m in enumerate(margins):
            row = [_f(m)]
            for name in names:
                f = by.get(name)
                if f is None:
                    row.append("-")
                    continue
                point = f["roc"][g]
                row.append(f"{_pct(point['detection_rate'])} / {point['false_alarms_per_hour']:.2f}")
            rows.append(row)
        lines += _table(headers, rows)
        lines += _matched_section(results.get("matched", {}).get(robot, {}))
        lines += ["", "### Isolation: which modules flag after a fault on each (runs)", ""]
        for name in names:
            f = by.get(name)
            if f is None or not f["confusion"]:
                continue
            ids = sorted(
                {int(m) for m in f["confusion"]} | {int(k) for r in f["confusion"].values() for k in r if k.isdigit()}
            )
            headers = ["faulty \\ flagged", *[str(m) for m in ids], "none", "runs"]
            rows = [
                [m, *[row.get(str(k), 0) for k in ids], row.get("none", 0), row.get("runs", 0)]
                for m, row in sorted(f["confusion"].items(), key=lambda kv: int(kv[0]))
            ]
            lines += [f"{name}:", "", *_table(headers, rows), ""]
        lines += _commissioning_section(results, robot)
        for unit, cal in _units(results, robot):
            lines += [
                "### Calibration" + (f" of {unit}" if unit != robot else ""),
                "",
                f"{len(cal.get('runs') or range(study['calibration_runs']))} fault-free runs of "
                f"{study['calibration_duration']:g} s; share of samples at a torque limit: {cal['limited_share']:.2%}.",
                "",
            ]
            headers = ["detector", *[f"module {m}: t_c [s] / rho_c [Nm]" for m in cal["tau_ref"]]]
            rows = []
            for name in names:
                c = cal["configs"].get(name)
                if c is None:
                    continue
                rows.append(
                    [name, *[f"{_f(c['modules'][m]['t_c'])} / {_f(c['modules'][m]['rho_c'])}" for m in cal["tau_ref"]]]
                )
            lines += _table(headers, rows)
            lines.append("")
    lines += _diagnosis_section(results)
    lines += _attribution_section(results.get("attribution") or {})
    if figures:
        lines += ["## Figures", ""]
        for path in _figures(results, out / "figures"):
            lines += [f"![{path.stem}](figures/{path.name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _shipping_section(shipping: dict[str, Any]) -> list[str]:
    """Issue 21's rule (experiments.shipping): each per-module detector's checks at its calibrated threshold."""
    if not shipping:
        return []
    lines = [
        "## What would ship (issue 21's rule)",
        "",
        "At each detector's calibrated threshold: the 95 % upper bound on false alarms per hour over all conditions "
        "(at most 0.5) and in the worst condition (at most 1.5), faults missed above the smallest detectable step, "
        "and the diagnosis above that step (kind right >= 95 %, step-like onsets' p95 error <= 20 ms, size's p95 "
        "error <= 20 %, the faulty module primary, the others' flags consequential). Detection at the matched rate "
        "of 0.5 per hour over all conditions ranks those that meet as many.",
        "",
    ]
    rows = []
    for robot, cell in shipping.items():
        for name in cell["ranking"]:
            d = cell["detectors"][name]
            c = d["checks"]
            pooled, each = c["false_alarms_pooled"], c["false_alarms_each_condition"]
            missed = c["no_miss_above_min_step"]["missed"]
            at = d.get("detection_at_pooled_limit") or {}

            def mark(key: str, text: str, checks: dict[str, Any] = c) -> str:
                return text if checks[key]["met"] else f"**{text}**"

            rows.append(
                [
                    robot,
                    name + (" (ships)" if cell["ships"] == name else ""),
                    mark(
                        "false_alarms_pooled",
                        f"{pooled['false_alarms']} in {pooled['hours']:.1f} h: < {pooled['upper']:.2f}",
                    ),
                    mark("false_alarms_each_condition", f"< {each['upper']:.2f} ({each['worst']})"),
                    mark("no_miss_above_min_step", ", ".join(f"{k}: {v}" for k, v in missed.items()) or "none"),
                    mark("kind_right", _pct(c["kind_right"]["value"])),
                    mark("onset_p95", _ms(c["onset_p95"]["value"])),
                    mark("size_p95", _pct(c["size_p95"]["value"])),
                    mark("faulty_primary", f"{c['faulty_primary']['consequential']} consequential"),
                    mark("neighbours_consequential", f"{c['neighbours_consequential']['primary']} primary"),
                    f"{_pct(at.get('detection_rate'))} (x{_f(at.get('margin'))})" if at else "not met",
                ]
            )
    lines += _table(
        [
            "robot", "detector", "false alarms pooled (95 % bound / h)", "worst condition", "missed above min. step",
            "kind right", "onset p95 [ms]", "size p95", "faulty module", "other modules", "detected at 0.5 / h",
        ],
        rows,
    )  # fmt: skip
    verdicts = [
        f"{robot}: **{cell['ships']}** meets every criterion."
        if cell["ships"]
        else f"{robot}: no detector meets every criterion."
        for robot, cell in shipping.items()
    ]
    lines += ["", "Misses in bold. " + " ".join(verdicts), ""]
    return lines


def _attribution_section(attribution: dict[str, Any]) -> list[str]:
    """The supervisor's attribution against the true faults, single-fault and two-fault runs apart."""
    if not any("two_faults" in by for by_name in attribution.values() for by in by_name.values()):
        return []
    lines = [
        "## Attribution with one fault and with two",
        "",
        "Primary recall: of the truly faulty modules that flagged, the share reported primary. Consequential "
        "precision: of the modules reported consequential, the share truly healthy. Runs all right: every flagged "
        "module so (issue 21: both at least 95 %). The rule is the supervisor's as it ships "
        "(`supervisor.attribution`: a credible signature whose onset interval meets none of the other fault's "
        "transitions is primary); before: the rule before issue 21 on the same alarms.",
        "",
    ]
    rows = []
    for robot, by_name in attribution.items():
        for name, by in by_name.items():
            for group in ("single", "two_faults"):
                for rule, suffix in (("as shipped", ""), ("before", "_before")):
                    a = by.get(group + suffix)
                    if a is None:
                        continue
                    rows.append(
                        [
                            robot,
                            name,
                            "two faults" if group == "two_faults" else "one fault",
                            rule,
                            a["runs"],
                            f"{_pct(a['primary_recall'])} ({a['faulty_primary']} of {a['faulty_flagged']})",
                            f"{_pct(a['consequential_precision'])} ({a['consequential_right']} of "
                            f"{a['consequential']})",
                            f"{a['runs_all_right']} of {a['runs']}",
                        ]
                    )
    lines += _table(
        [
            "robot",
            "detector",
            "runs of",
            "rule",
            "runs",
            "primary recall",
            "consequential precision",
            "runs all right",
        ],
        rows,
    )
    lines.append("")
    return lines


def _units(results: dict[str, Any], robot: str) -> list[tuple[str, dict[str, Any]]]:
    """The robot's calibrations: one, or one per instance (``robot#k``)."""
    return [(u, c) for u, c in results["calibration"].items() if c.get("robot", u) == robot]


def _commissioning_section(results: dict[str, Any], robot: str) -> list[str]:
    """Each instance's identified robot file against its drawn truth (eq (4)-(6)'s part of it)."""
    units = {u: c for u, c in (results.get("commissioning") or {}).items() if c["robot"] == robot}
    if not units:
        return []
    names = ("rotor_inertia", "B", "Fc", "Fs", "Ftau")
    lines = [
        "### Commissioning: each instance's robot file from its own excitation",
        "",
        "The detectors of each instance know the robot file `mrr identify` gave from that instance's excitation "
        "run (validated on a second run); the controller knows the shipped file. Each cell: the identified value's "
        "error off the drawn truth's eq (4)-(6) value, in % and in standard errors (a truth model outside eq "
        "(4)-(6), such as LuGre or a drift, has no such value to match: there the error is the model's, not "
        "the identification's); refused: the excitation could not tell it, and the shipped file's value stayed.",
        "",
    ]
    headers = ["instance", "module", *names]
    rows = []
    for unit, c in units.items():
        for m, params in c["modules"].items():
            cells = []
            for n in names:
                p = params[n]
                rel = p["value"] / p["truth"] - 1.0 if p["truth"] else math.nan
                if p.get("refused"):
                    cells.append(f"refused (the file's value: {100 * rel:+.2f} %)")
                    continue
                z = (p["value"] - p["truth"]) / p["std_error"] if p["std_error"] else math.nan
                cells.append(f"{100 * rel:+.2f} % ({z:+.1f})")
            rows.append([unit + (f" ({c['condition']})" if c.get("condition") else ""), m, *cells])
    return [*lines, *_table(headers, rows), ""]


def _matched_section(by_condition: dict[str, Any]) -> list[str]:
    """Each detector at the same false-alarm rates (experiments.matched): factor, false alarms and their 95 %
    bound, detection with its interval; McNemar's test of each pair on the same fault runs."""
    lines: list[str] = []
    # the conditions, then their pool
    for condition, cell in sorted(by_condition.items(), key=lambda kv: kv[0] == POOLED):
        watched = ", ".join(f"{n} {h:.2f} h" for n, h in cell["hours"].items())
        lines += [
            "",
            f"### At matched false-alarm rates ({condition}; monitored: {watched})",
            "",
            "Each detector at the smallest factor on its rho_c whose false alarms per hour are at most the target: "
            "factor, false alarms (95 % upper bound per hour), detection (95 % interval). McNemar's exact test "
            "compares two detectors on the same fault runs at those factors.",
            "",
        ]
        names = sorted({n for p in cell["points"] for n in p["detectors"]})
        rows = []
        for p in cell["points"]:
            row: list[object] = [f"<= {p['target']:g} / h"]
            for name in names:
                d = p["detectors"].get(name)
                if d is None:
                    row.append("not met")
                    continue
                lo, hi = d["detection_interval"] or (None, None)
                row.append(
                    f"x{_f(d['margin'])}: {d['false_alarms']} fa (< {d['false_alarms_per_hour_upper']:.2f}/h), "
                    f"{_pct(d['detection_rate'])} [{_pct(lo)}, {_pct(hi)}]"
                )
            rows.append(row)
        lines += _table(["target", *names], rows)
        pairs = [(p["target"], q) for p in cell["points"] for q in p["pairs"] if q["a_only"] + q["b_only"] > 0]
        if pairs:
            lines += ["", "Pairs that differ (runs only the first / only the second detected, exact p):", ""]
            lines += _table(
                ["target", "pair", "runs", "only first", "only second", "p"],
                [[f"{t:g}", f"{q['a']} vs {q['b']}", q["runs"], q["a_only"], q["b_only"], f"{q['p']:.3g}"]
                 for t, q in pairs],
            )  # fmt: skip
    return lines


def _figures(results: dict[str, Any], folder: Path) -> list[Path]:
    import matplotlib  # noqa: PLC0415 - plotting is optional and only here

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    folder.mkdir(parents=True, exist_ok=True)
    figs = results["figures"]
    names = list(results["study"]["candidates"])
    robots = list(figs)
    colors = {name: f"C{k}" for k, name in enumerate(names)}
    written = []

    # ROC per robot
    fig, axes = plt.subplots(1, len(robots), figsize=(5.2 * len(robots), 4.2), squeeze=False)
    for ax, robot in zip(axes[0], robots, strict=True):
        for name in names:
            f = figs[robot].get(name)
            if f is None:
                continue
            x = [max(p["false_alarms_per_hour"], 1e-2) for p in f["roc"]]
            y = [100 * (p["detection_rate"] or 0.0) for p in f["roc"]]
            ax.plot(x, y, "-o", ms=3, color=colors[name], label=name)
            unit = results["study"]["margins"].index(1.0)
            ax.plot([x[unit]], [y[unit]], "s", ms=8, mfc="none", color=colors[name])
        ax.set_xscale("log")
        ax.set_xlabel("false alarms per hour (0 drawn at 0.01)")
        ax.set_ylabel("faults detected [%]")
        ax.set_title(f"{robot}: threshold x {results['study']['margins'][0]:g}..{results['study']['margins'][-1]:g}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("ROC (square: the calibrated threshold)")
    fig.tight_layout()
    written.append(_save(fig, folder / "roc.png", plt))

    # ROC per robot and condition (where a robot has several): the same curves cell by cell, the matched rates'
    # targets drawn across them
    matched = results.get("matched", {})
    by_robot = {
        r: {
            c: cell for c, cell in sorted(matched.get(r, {}).items(), key=lambda kv: kv[0] == POOLED) if cell.get("roc")
        }
        for r in robots
    }  # the conditions, then their pool
    if any(len(by) > 1 for by in by_robot.values()):
        columns = max(len(by) for by in by_robot.values())
        fig, axes = plt.subplots(
            len(robots), columns, figsize=(3.4 * columns, 3.0 * len(robots)), squeeze=False, sharex=True, sharey=True
        )
        for r_i, robot in enumerate(robots):
            for c_i in range(columns):
                ax = axes[r_i][c_i]
                panels = list(by_robot[robot].items())
                if c_i >= len(panels):
                    ax.axis("off")
                    continue
                condition, cell = panels[c_i]
                for name in names:
                    roc = cell["roc"].get(name)
                    if roc is None:
                        continue
                    x = [max(p["false_alarms_per_hour"], 1e-2) for p in roc]
                    y = [100 * (p["detection_rate"] or 0.0) for p in roc]
                    ax.plot(x, y, "-o", ms=2, color=colors[name], label=name)
                for p in cell["points"]:
                    ax.axvline(max(p["target"], 1e-2), color="0.6", lw=0.8, ls=":")
                ax.set_xscale("log")
                ax.set_title(f"{robot}: {condition}", fontsize=8)
                ax.grid(True, which="both", alpha=0.3)
                if r_i == len(robots) - 1:
                    ax.set_xlabel("false alarms / h (0 at 0.01)", fontsize=8)
                if c_i == 0:
                    ax.set_ylabel("detected [%]", fontsize=8)
        labelled = [ax for row in axes for ax in row if ax.get_legend_handles_labels()[0]]
        if labelled:
            labelled[0].legend(fontsize=7)
        fig.suptitle("ROC per condition (dotted: the matched rates' targets)")
        fig.tight_layout()
        written.append(_save(fig, folder / "roc_by_condition.png", plt))

    # detection against size relative to the smallest detectable step
    edges = [0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, math.inf]
    fig, axes = plt.subplots(1, len(robots), figsize=(5.2 * len(robots), 4.2), squeeze=False)
    for ax, robot in zip(axes[0], robots, strict=True):
        for name in names:
            f = figs[robot].get(name)
            if f is None:
                continue
            xs, ys = [], []
            for lo, hi in itertools.pairwise(edges):
                hits = [hit for r, hit, _ in f["sized"] if lo <= r < hi]
                if hits:
                    xs.append(math.sqrt(max(lo, 0.125) * (hi if math.isfinite(hi) else 16.0)))
                    ys.append(100 * sum(hits) / len(hits))
            ax.plot(xs, ys, "-o", ms=3, color=colors[name], label=name)
        ax.axvline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_xlabel("fault's mean |output error| / its smallest detectable step (eq (35); + b for eq (31))")
        ax.set_ylabel("detected [%]")
        ax.set_title(robot)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Detection against fault size (dashed: the smallest step eq (35) lets through)")
    fig.tight_layout()
    written.append(_save(fig, folder / "detection_vs_size.png", plt))

    # delay against size per kind
    kinds = sorted({k["kind"] for by in figs.values() for f in by.values() for k in f["by_kind_and_size"]})
    fig, axes = plt.subplots(len(robots), len(kinds), figsize=(3.4 * len(kinds), 3.0 * len(robots)), squeeze=False)
    for r_i, robot in enumerate(robots):
        for k_i, kind in enumerate(kinds):
            ax = axes[r_i][k_i]
            for name in names:
                f = figs[robot].get(name)
                if f is None:
                    continue
                cells = [c for c in f["by_kind_and_size"] if c["kind"] == kind and c["delay_p50"] is not None]
                if not cells:
                    continue
                sizes = [c["size"] for c in cells]
                p50 = [c["delay_p50"] for c in cells]
                p95 = [c["delay_p95"] for c in cells]
                ax.errorbar(
                    sizes,
                    p50,
                    yerr=[[0.0] * len(p50), [hi - lo for lo, hi in zip(p50, p95, strict=True)]],
                    fmt="-o",
                    ms=3,
                    capsize=2,
                    color=colors[name],
                    label=name,
                )
            ax.set_title(f"{robot}: {kind}", fontsize=9)
            drawn = sorted(
                {
                    c["size"]
                    for by in figs.values()
                    for f in by.values()
                    for c in f["by_kind_and_size"]
                    if c["kind"] == kind
                }
            )
            if len(drawn) == 1:  # one size (free-swinging): a readable axis around it, not matplotlib's +-5 %
                ax.set_xlim(drawn[0] - 0.5, drawn[0] + 0.5)
                ax.set_xticks(drawn)
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
            if r_i == len(robots) - 1:
                ax.set_xlabel("size")
            if k_i == 0:
                ax.set_ylabel("delay p50 (bar: p95) [s]")
    # the legend on the first panel that has a curve (a kind a small draw never detected has none)
    labelled = [ax for row in axes for ax in row if ax.get_legend_handles_labels()[0]]
    if labelled:
        labelled[0].legend(fontsize=7)
    fig.tight_layout()
    written.append(_save(fig, folder / "delay_vs_size.png", plt))

    # confusion matrices: one row of panels per robot
    fig, axes = plt.subplots(len(robots), len(names), figsize=(2.6 * len(names), 2.6 * len(robots)), squeeze=False)
    for r_i, robot in enumerate(robots):
        for c_i, name in enumerate(names):
            ax = axes[r_i][c_i]
            f = figs[robot].get(name)
            conf = (f or {}).get("confusion") or {}
            ids = sorted(int(m) for m in _units(results, robot)[0][1]["tau_ref"])
            matrix = [
                [conf.get(str(i), {}).get(str(j), 0) / max(conf.get(str(i), {}).get("runs", 0), 1) for j in ids]
                for i in ids
            ]
            ax.imshow(matrix, vmin=0.0, vmax=1.0, cmap="Blues")
            if len(ids) <= 7:
                for i in range(len(ids)):
                    for j in range(len(ids)):
                        ax.text(
                            j, i, f"{matrix[i][j]:.0%}" if matrix[i][j] else "", ha="center", va="center", fontsize=6
                        )
            ax.set_xticks(range(len(ids)), [str(m) for m in ids], fontsize=7)
            ax.set_yticks(range(len(ids)), [str(m) for m in ids], fontsize=7)
            ax.set_title(f"{robot}\n{name}", fontsize=8)
            if c_i == 0:
                ax.set_ylabel("faulty module")
            if r_i == len(robots) - 1:
                ax.set_xlabel("flagged module")
    fig.suptitle("Isolation: share of fault runs in which each module flags")
    fig.tight_layout()
    written.append(_save(fig, folder / "confusion.png", plt))

    # the diagnosed kind against the true one, for each robot's recommended detector
    diag = results.get("diagnosis") or {}
    shown = [(r, results["recommended"][r]["name"]) for r in robots if results["recommended"].get(r, {}).get("name")]
    shown = [(r, n) for r, n in shown if diag.get(r, {}).get(n, {}).get("confusion")]
    if shown:
        fig, axes = plt.subplots(1, len(shown), figsize=(4.4 * len(shown), 4.4), squeeze=False)
        for ax, (robot, name) in zip(axes[0], shown, strict=True):
            d = diag[robot][name]
            cols, true_kinds = d["diagnosed_kinds"], list(d["confusion"])
            counts = [[d["confusion"][k].get(c, 0) for c in cols] for k in true_kinds]
            share = [[v / max(sum(row), 1) for v in row] for row in counts]
            ax.imshow(share, vmin=0.0, vmax=1.0, cmap="Greens")
            for i, row in enumerate(counts):
                for j, v in enumerate(row):
                    if v:
                        ax.text(j, i, str(v), ha="center", va="center", fontsize=7)
            ax.set_xticks(range(len(cols)), [c.replace("_", " ") for c in cols], rotation=45, ha="right", fontsize=7)
            ax.set_yticks(range(len(true_kinds)), [k.replace("_", " ") for k in true_kinds], fontsize=7)
            ax.set_title(f"{robot}\n{name}: {_pct(d['kind_accuracy'])} right", fontsize=8)
            ax.set_xlabel("diagnosed")
        axes[0][0].set_ylabel("true kind")
        fig.suptitle("Diagnosis: the kind of fault, runs (the shipped detector)")
        fig.tight_layout()
        written.append(_save(fig, folder / "diagnosis_kinds.png", plt))
    return written


def _ms(x: float | None) -> str:
    return _f(None if x is None else 1e3 * x)


def _roles(counts: dict[str, int]) -> str:
    return f"{counts['consequential']} / {counts['primary']}"


def _diagnosis_section(results: dict[str, Any]) -> list[str]:
    """The diagnosis on the fault runs (experiments.diagnosis): per robot and detector, then each kind matrix."""
    diag = results.get("diagnosis") or {}
    if not diag:
        return []
    names = list(results["study"]["candidates"])
    lines = [
        "## Diagnosis",
        "",
        "Each fault run's flags diagnosed as the agents do (`module_agent.core.diagnose_flag`: the samples an agent "
        "keeps, a first fit 0.3 s after the flag, then up to 1 s or the fault's end), and attributed as the "
        "supervisor does (`supervisor.attribution`): the final state of the live view. Kind: right among the "
        "faulty modules that flagged (and among those whose fault was above the smallest step the threshold lets "
        "through). Onset error: |estimated - effective onset|, the effective onset being the first sample where "
        "the actuator delivered other than commanded; step-like: bias, free-swinging, gain loss. Size error: RMS "
        "of the fitted zeta(t) minus the true one over the fit, relative to the true RMS. Roles: consequential / "
        "primary, for the faulty module (all should be primary) and for the other modules that flagged (all "
        "should be consequential); after its end: flags after an ending fault's end; payload: runs with a payload "
        "picked up or released.",
        "",
    ]
    headers = [
        "robot",
        "detector",
        "kind right (above min. step)",
        "onset error p50 / p95 [ms], step-like (above min. step)",
        "size error p50 / p95 (above min. step)",
        "faulty: cons. / prim.",
        "others: cons. / prim.",
        "others after its end",
        "others, payload runs",
    ]
    rows = []
    for robot, name, d in _each_diagnosed(diag, names):
        onset, size = d["onset_error_step_like"], d["size_error"]
        onset_a, size_a = d["onset_error_step_like_above_min_step"], d["size_error_above_min_step"]
        rows.append(
            [
                robot,
                name,
                f"{_pct(d['kind_accuracy'])} of {d['diagnosed']} ({_pct(d['kind_accuracy_above_min_step'])} of "
                f"{d['above_min_step']})",
                f"{_ms(onset['p50'])} / {_ms(onset['p95'])} ({_ms(onset_a['p50'])} / {_ms(onset_a['p95'])})",
                f"{_pct(size['p50'])} / {_pct(size['p95'])} ({_pct(size_a['p50'])} / {_pct(size_a['p95'])})",
                _roles(d["faulty"]["all"]),
                _roles(d["neighbours"]["all"]),
                _roles(d["neighbours"]["ended"]),
                _roles(d["neighbours"]["payload"]),
            ]
        )
    lines += _table(headers, rows)
    lines += ["", "### Onset and size errors per fault kind (p50 / p95)", ""]
    kinds = ["free_swing", "ramp", "saturation", "bias", "gain_loss"]
    rows = []
    for robot, name, d in _each_diagnosed(diag, names):
        cells = []
        for kind in kinds:
            o, z = d["onset_error"].get(kind), d["size_error_by_kind"].get(kind)
            cells.append(
                "-"
                if o is None
                else f"{_ms(o['p50'])} / {_ms(o['p95'])} ms; "
                + ("-" if z is None else f"{_pct(z['p50'])} / {_pct(z['p95'])}")
            )
        rows.append([robot, name, *cells])
    lines += _table(["robot", "detector", *kinds], rows)
    lines += [
        "",
        "### Onset intervals: how often [earliest, latest] holds the fault's own onset (its 95 % interval); width p50 "
        "/ p95 [ms]",
        "",
        "Against the fault's onset, not the effective one: a clip or a gain loss that bites later must widen the "
        "interval back to where the data cannot tell (issue 21: at least 95 % for every kind). Every fault of the "
        "fault runs, both of a two-fault run's (a module latched before its own fault began left out); widths of "
        "the intervals bounded below.",
        "",
    ]
    rows = []
    for robot, name, d in _each_diagnosed(diag, names):
        cells = []
        for kind in kinds:
            c = (d.get("onset_interval") or {}).get(kind)
            lo, hi = (c or {}).get("coverage_interval") or (None, None)
            cells.append(
                "-"
                if c is None
                else f"{_pct(c['coverage'])} of {c['n']} [{_pct(lo)}, {_pct(hi)}]; "
                f"{_ms(c['width_p50'])} / {_ms(c['width_p95'])}"
                + (f"; {c['unbounded']} unbounded below" if c.get("unbounded") else "")
            )
        rows.append([robot, name, *cells])
    lines += _table(["robot", "detector", *kinds], rows)
    lines += ["", "### Kind: true (rows) against diagnosed (columns), faulty modules that flagged", ""]
    for robot, name, d in _each_diagnosed(diag, names):
        if d["confusion"]:
            cols = d["diagnosed_kinds"]
            rows = [[k, *[row.get(c, 0) for c in cols]] for k, row in d["confusion"].items()]
            lines += [f"{robot}, {name}:", "", *_table(["true \\ diagnosed", *cols], rows), ""]
    return lines


def _each_diagnosed(diag: dict[str, Any], names: Sequence[str]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """(robot, detector, its diagnosis figures) for each robot's detectors that have them, in ``names``' order."""
    for robot, by in diag.items():
        for name in names:
            if by.get(name) is not None:
                yield robot, name, by[name]


def _save(fig: Any, path: Path, plt: Any) -> Path:
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
