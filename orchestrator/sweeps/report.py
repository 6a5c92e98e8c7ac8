"""``DIR/report.md`` of a sweep: the design, the runs' outcomes, per arm the metrics' spread, per
swept name the medians at each value, and the figures (``orchestrator.sweeps.figures``)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from orchestrator.studies.report import METRICS, number
from orchestrator.sweeps import figures
from orchestrator.sweeps.definitions import Arm, Sweep
from orchestrator.sweeps.summary import COMPLETED, curve, overall


def write(sweep: Sweep, rows: list[dict], directory: Path, elapsed: float | None = None) -> Path:
    """The figures and report.md in ``directory``; the report's path."""
    directory = Path(directory)
    pictures = {name: figures.against(sweep, rows, name, directory) for name in sweep.names}
    maps = {arm: figures.heatmap(sweep, rows, arm, directory) for arm in figures.heatmap_arms(sweep)}
    arms = figures.by_arm(rows, sweep)
    status = Counter(r["status"] for r in rows)
    parts = [
        f"# Sweep {sweep.name}",
        "",
        sweep.description or "",
        "",
        f"Sweep file: `{sweep.path.name}`. {len(rows)} runs: "
        + ", ".join(f"{n} {s}" for s, n in sorted(status.items()))
        + (f"; {elapsed:.0f} s wall time." if elapsed is not None else "."),
        "Statistics are over the completed runs; a diverged run is counted, its partial metrics are not used.",
        "",
        "## Arms",
        "",
        "| arm | label | scenario | fixed | swept | window [s] | runs | not completed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for arm in sweep.arms.values():
        r = arms[arm.name]
        fixed = ", ".join(f"{k} = {v:g}" for k, v in arm.sets.items()) or "—"
        parts.append(
            f"| `{arm.name}` | {arm.label} | `{arm.scenario.name}` | {fixed} | {', '.join(arm.names) or '—'} "
            f"| {_seconds(arm.window[0])}–{_seconds(arm.window[1])} | {len(r)} "
            f"| {sum(x['status'] != COMPLETED for x in r)} |"
        )
    parts += ["", "## Design", "", *_design(sweep), "", "## Metrics per arm", ""]
    for arm in sweep.arms.values():
        parts += [
            f"### {arm.label} (`{arm.name}`)",
            "",
            "| metric | median | 10 % | 90 % | min | max |",
            "|---|---|---|---|---|---|",
        ]
        for metric in sweep.metrics:
            o = overall(arms[arm.name], metric)
            parts.append(
                f"| {figures.heading(metric)} | "
                + " | ".join(number(o[k]) for k in ("median", "p10", "p90", "min", "max"))
                + " |"
            )
        parts.append("")
    for name in sweep.names:
        parts += [f"## Against `{name}`", ""]
        for arm in (a for a in sweep.arms.values() if name in a.names):
            parts += _medians(arm, arms[arm.name], name, sweep.metrics)
        parts += [f"![metrics against {name}]({pictures[name].name})", ""]
    if maps:
        parts += ["## Heatmaps", ""] + [f"![{a}]({p.name})\n" for a, p in maps.items()]
    parts += [
        "## Metric definitions",
        "",
        *(f"- **{figures.heading(m)}** (`{m}`): {METRICS[m][1]}" for m in sweep.metrics if m in METRICS),
        "",
        "The metrics are the studies' (docs/metrics.md#metric-definitions), over each arm's window.",
    ]
    path = directory / "report.md"
    path.write_text("\n".join(parts) + "\n")
    return path


def _seconds(value: float) -> str:
    return "end" if value == float("inf") else f"{value:g}"


def _design(sweep: Sweep) -> list[str]:
    lines = [
        f"- seeds: {', '.join(map(str, sweep.seeds))} (each sets the scenario's `seed` and "
        + (
            ", ".join(f"`{p}`" for p in sweep.seed_parameters)
            if sweep.seed_parameters is not None
            else "every parameter named `seed`"
        )
        + ")"
    ]
    for scale, members in sweep.scales.items():
        lines.append(f"- scale `{scale}`: a factor on {', '.join(f'`{m}`' for m in members)} (their value in the arm)")
    seen: set[str] = set()
    for arm in sweep.arms.values():
        for name, values in arm.grid.items():
            if (name, tuple(values)) not in seen:
                seen.add((name, tuple(values)))
                lines.append(f"- grid `{name}` ({arm.name}): {', '.join(f'{v:.4g}' for v in values)}")
        if arm.sample and id(arm.sample) not in seen:
            seen.add(id(arm.sample))
            dists = ", ".join(f"`{d.name}` {d.kind} [{d.a:g}, {d.b:g}]" for d in arm.sample.distributions)
            lines.append(
                f"- sample ({arm.name}): {arm.sample.n} points, {arm.sample.method}, seed {arm.sample.seed}: {dists}"
            )
    return lines


def _medians(arm: Arm, rows: list[dict], name: str, metrics: list[str]) -> list[str]:
    """A table of the medians at each value (or bin) of ``name`` for one arm."""
    curves = {m: curve(rows, name, m, name not in arm.grid) for m in metrics}
    first = next((c for c in curves.values() if c is not None), None)
    if first is None:
        return []
    label = f"{name} (bin median)" if first.binned else name
    lines = [
        f"{arm.label}, medians:",
        "",
        f"| {label} | runs | not completed | " + " | ".join(figures.heading(m) for m in metrics) + " |",
        "|---|---|---|" + "---|" * len(metrics),
    ]
    for i, x in enumerate(first.x):
        lines.append(
            f"| {x:.4g} | {first.runs[i]} | {first.failed[i]} | "
            + " | ".join(number(float(curves[m].median[i])) if curves[m] is not None else "—" for m in metrics)
            + " |"
        )
    return lines + [""]
