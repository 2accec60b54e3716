"""The benchmark report: DIR/report.md and a self-contained DIR/report.html (inline SVG, no external assets)."""

from __future__ import annotations

import html
import json
from pathlib import Path

from citsim.app.bench import plots
from citsim.app.bench.suite import Suite
from citsim.app.bench.paired import BASELINE, CONDITIONAL, MARGINAL, Paired, oracle_gap, paired_table
from citsim.app.bench.tables import HEADLINE, METRICS, format_estimate, group_table, rescore_against_oracle
from citsim.app.closed_loop_metrics import TTC_HORIZON_S
from envs import fileio

KINDS = {name: kind for name, _, kind, _ in METRICS}
LABELS = {name: label for name, label, _, _ in METRICS}
METRICS_DOC = "docs/metrics.md"


def _sections(table: list[dict]) -> dict[tuple[str, str], list[dict]]:
    out: dict[tuple[str, str], list[dict]] = {}
    for entry in table:
        out.setdefault((entry["scenario"], entry["traffic"]), []).append(entry)
    return out


def _rows_of(section: list[dict], names) -> tuple[list[str], list[list[str]]]:
    header = ["planner", "episodes", *[LABELS[n] for n in names]]
    body = [[e["planner"], str(e["episodes"]), *[format_estimate(e["metrics"][n], KINDS[n]) for n in names]]
            for e in section]
    return header, body


def _markdown_table(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def _html_table(header: list[str], body: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in body)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"


def _recording_lines(recordings: dict) -> list[tuple[str, str, str | None, str]]:
    """(planner, episode key, file or None, note) per recorded worst episode."""
    out = []
    for planner, entry in recordings.items():
        if entry.get("file"):
            note = f"score {entry['score']:.3f}" + ("" if entry.get("reproduced") else
                                                     "; the re-run did not reproduce the stored metrics")
            out.append((planner, entry["key"], f"recordings/{entry['file']}", note))
        else:
            out.append((planner, entry["key"], None, f"no recording: {entry.get('error', 'not made')}"))
    return out


FIRST_ORDER = (MARGINAL, "cv", "cslstm", "pip", "cit", CONDITIONAL)  # the first table's rows, then any others


def _paired_text(p: Paired | None, digits: int = 3) -> str:
    if p is None or p.mean is None:
        return "–"
    text = f"{p.mean:+.{digits}f}"
    return text + (f" [{p.low:+.{digits}f}, {p.high:+.{digits}f}]" if p.low is not None else "")


def paired_sections(rows: list[dict], table: list[dict]) -> list[tuple[str, str, list[str], list[list[str]]]]:
    """(title, note, header, body) per scenario x traffic with the baseline or both oracles: seed-paired differences."""
    paired = {(e["scenario"], e["traffic"], e["planner"]): e for e in paired_table(rows)}
    gaps = oracle_gap(rows)
    out = []
    for (scenario, traffic), section in _sections(table).items():
        if not any(e["planner"] == BASELINE for e in section) and (scenario, traffic) not in gaps:
            continue
        order = {name: i for i, name in enumerate(FIRST_ORDER)}
        section = sorted(section, key=lambda e: order.get(e["planner"], len(order)))
        header = ["planner", "episodes", "score", "success", "time to goal (s)", "discomfort caused (s)",
                  f"Δ score vs {BASELINE}", f"Δ time to goal vs {BASELINE} (s)", "success +/− (McNemar p)",
                  "between the oracles"]
        body = []
        for e in section:
            m, d = e["metrics"], paired[(scenario, traffic, e["planner"])]
            mcnemar = (f"+{d['success_wins']}/−{d['success_losses']} (p={d['mcnemar_p']:.3f})"
                       if "mcnemar_p" in d else "–")
            body.append([e["planner"], str(e["episodes"]), format_estimate(m["score"], "mean"),
                         format_estimate(m["success"], "rate"), format_estimate(m["time_to_goal_s"], "mean"),
                         format_estimate(m["follower_hard_brake_s"], "mean"), _paired_text(d.get("score")),
                         _paired_text(d.get("time_to_goal_s"), 2), mcnemar,
                         _paired_text(d.get("oracle_position"), 2)])
        gap = gaps.get((scenario, traffic))
        note = (f"What conditional prediction can buy here: {CONDITIONAL} − {MARGINAL} score "
                f"{_paired_text(gap['score'])} over {gap['seeds']} seeds "
                f"({'significant' if gap['score'].significant else 'not significant'} at 95 %)." if gap else
                f"Run both {MARGINAL} and {CONDITIONAL} to measure what conditional prediction can buy here.")
        out.append((f"{scenario}, {traffic} traffic", note, header, body))
    return out


def figures(rows: list[dict], table: list[dict], planners: list[str]) -> dict[str, str]:
    """Title -> inline SVG."""
    scored = rescore_against_oracle(rows)
    scores: dict[str, dict[str, list[float]]] = {}
    risk: dict[str, dict[str, list[tuple[float, float]]]] = {}
    latency: dict[str, list[float]] = {}
    for r in scored:
        group = f"{r['scenario']}/{r['traffic']}"
        scores.setdefault(group, {}).setdefault(r["planner"], []).append(r["score"])
        ttc = TTC_HORIZON_S if r["min_ttc_s"] is None else min(r["min_ttc_s"], TTC_HORIZON_S)
        risk.setdefault(group, {}).setdefault(r["planner"], []).append((r["mean_speed_mps"], ttc))
        if r.get("latency_p95_ms") is not None:
            latency.setdefault(r["planner"], []).append(r["latency_p95_ms"])
    out = {
        "Episode scores": plots.score_distributions(scores, planners),
        "Success and at-fault collision rates (95 % Wilson intervals)": plots.rates(
            table, planners, [("success", "success"), ("at_fault_collision", "at-fault collision")]),
        "Speed against risk (each dot an episode; dashed: the 0.95 s TTC bound)": plots.speed_vs_risk(risk, planners),
    }
    positions: dict[str, dict[str, tuple[float, float, float]]] = {}
    for e in paired_table(rows):
        place = e.get("oracle_position")
        if place is not None and place.low is not None:
            positions.setdefault(f"{e['scenario']}/{e['traffic']}", {})[e["planner"]] = (place.mean, place.low, place.high)
    if positions:
        out["Where each planner lies between the marginal and the conditional oracle (mean score, 95 % bootstrap "
            "interval over seeds)"] = plots.between_oracles(positions, planners)
    if latency:
        out["Planning latency (planners without a planning cycle, like idm, have none)"] = plots.latency(latency, planners)
    return out


CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}th{background:#f2f2f2}
td:first-child,th:first-child{text-align:left}figure{margin:1em 0}figcaption{font-weight:bold;margin-bottom:.3em}
code{background:#f4f4f4;padding:1px 4px}"""


def write_report(out: Path, suite: dict, rows: list[dict], recordings: dict, command: str,
                 failed: list[str] = ()) -> list[dict]:
    """Write report.md and report.html into ``out``; returns the group table (JSON-ready).

    ``failed`` names the episodes that raised: the report says they are missing.
    """
    out = Path(out)
    table = group_table(rows)
    present = {r["planner"] for r in rows}
    planners = [p for p in map(Suite.label, suite["planners"]) if p in present]  # the suite's order: stable colours
    sections = _sections(table)
    intro = (f"Suite **{suite['name']}**: {len(rows)} episodes; scenarios {', '.join(suite['scenarios'])}; "
             f"planners {', '.join(suite['planners'])}; seeds {suite['seed']}..{suite['seed'] + suite['episodes'] - 1}; "
             f"traffic {', '.join(suite['traffic'])}. Each cell: mean [95 % confidence interval] "
             f"(Wilson for rates, Student t for means). Metric definitions: {METRICS_DOC}. "
             f"The score is the success-weighted time to goal (highway: speed) with the discomfort caused to "
             f"others; in the nuPlan score progress is relative to the oracle on the same seed where the oracle "
             f"ran, else to driving at the desired speed.")
    if failed:
        intro += (f" {len(failed)} episode(s) failed and are missing (the same command runs them again): "
                  f"{', '.join(failed)}.")
    md = [f"# citsim benchmark: {suite['name']}", "", intro, "", f"Command: `{command}`", ""]
    body = [f"<h1>citsim benchmark: {html.escape(suite['name'])}</h1>",
            f"<p>{html.escape(intro).replace('**', '')}</p>", f"<p>Command: <code>{html.escape(command)}</code></p>"]
    paired = paired_sections(rows, table)
    if paired:
        explain = (f"Seed-paired against {BASELINE}: mean difference [percentile bootstrap 95 % interval over seeds]; "
                   f"time to goal on the seeds both reached it; success: seeds only this planner / only {BASELINE} "
                   f"succeeded on, with McNemar's exact p; between the oracles: (score − {MARGINAL}) / "
                   f"({CONDITIONAL} − {MARGINAL}). Discomfort caused: seconds followers brake beyond 3 m/s². "
                   f"Recorded scenes (groups FOLDER/*) pair by scene instead of by seed: each scene has one instance.")
        md += ["## Paired comparison", "", explain, ""]
        body += ["<h2>Paired comparison</h2>", f"<p>{html.escape(explain)}</p>"]
        for title, note, header, lines in paired:
            md += [f"### {title}", "", _markdown_table(header, lines), "", note, ""]
            body += [f"<h3>{html.escape(title)}</h3>", _html_table(header, lines), f"<p>{html.escape(note)}</p>"]
    for (scenario, traffic), section in sections.items():
        title = f"{scenario}, {traffic} traffic"
        header, lines = _rows_of(section, HEADLINE)
        md += [f"## {title}", "", _markdown_table(header, lines), ""]
        body += [f"<h2>{html.escape(title)}</h2>", _html_table(header, lines)]
    for caption, svg in figures(rows, table, planners).items():
        body.append(f"<figure><figcaption>{html.escape(caption)}</figcaption>{svg}</figure>")
    md += ["## All metrics", ""]
    body.append("<h2>All metrics</h2>")
    names = [n for n, *_ in METRICS]
    for (scenario, traffic), section in sections.items():
        header, lines = _rows_of(section, names)
        md += [f"### {scenario}, {traffic} traffic", "", _markdown_table(header, lines), ""]
        body += [f"<h3>{html.escape(scenario)}, {html.escape(traffic)} traffic</h3>", _html_table(header, lines)]
    md += ["## Worst episode of each planner (Rerun recordings: open with `rerun FILE`)", ""]
    body.append("<h2>Worst episode of each planner</h2><ul>")
    for planner, key, file, note in _recording_lines(recordings):
        md.append(f"- {planner}: `{key}` – " + (f"[{file}]({file}), {note}" if file else note))
        link = f'<a href="{html.escape(file)}">{html.escape(file)}</a>, ' if file else ""
        body.append(f"<li>{html.escape(planner)}: <code>{html.escape(key)}</code> – {link}{html.escape(note)}</li>")
    body.append("</ul><p>Open a recording with <code>rerun FILE</code>.</p>")
    fileio.write_atomic(out / "report.md", "\n".join(md) + "\n")
    page = (f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>citsim benchmark: "
            f"{html.escape(suite['name'])}</title><style>{CSS}</style></head><body>{''.join(body)}</body></html>\n")
    fileio.write_atomic(out / "report.html", page)
    return [{**{k: v for k, v in e.items() if k != "metrics"},
             "metrics": {n: est.to_json() for n, est in e["metrics"].items()}} for e in table]
