"""The report as one self-contained HTML page (tables, figures as base64 PNG, the verdict)."""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping
from typing import Any

import numpy as np

from radcal.evaluate import metrics
from radcal.evaluate.report_input import (
    ReportInput,
)
from radcal.types import PARAMETER_NAMES

# --- the page ---------------------------------------------------------------------------------

_CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0 auto;max-width:1250px;padding:16px 28px;color:#222}
h1{margin-bottom:4px} h2{border-bottom:2px solid #e4e4e4;padding-bottom:4px;margin-top:34px}
table{border-collapse:collapse;margin:8px 0 16px;font-size:13px}
th,td{border:1px solid #d5d5d5;padding:3px 8px;text-align:right} th{background:#f3f5f8}
td.name,th.name{text-align:left;font-weight:600}
tr.truth td{background:#fff8e1} tr.initial td{color:#666}
.lvl-good{background:#e5f5e0} .lvl-fair{background:#fff5d6} .lvl-poor{background:#fde0dd}
img.figure{max-width:100%;border:1px solid #eee;margin:6px 0}
.headline{display:flex;gap:14px;flex-wrap:wrap}
.card{border:1px solid #ddd;border-radius:6px;padding:8px 14px;background:#fafbfc;min-width:120px}
.card .v{font-size:20px;font-weight:600} .card .k{font-size:12px;color:#666}
.muted{color:#666;font-size:13px} .warn{color:#a33}
ul.verdict li{margin:4px 0}
"""


def _num(v: float, digits: int) -> str:
    """A numeric table cell whose full-precision value is in data-value (what the tests compare)."""
    if v is None or not np.isfinite(v):
        return '<td data-value="nan">–</td>'
    return f'<td data-value="{float(v)!r}">{v:.{digits}f}</td>'


_DIGITS = {"deg": 3, "m": 4}


def _table_html(table_id: str, rows: list[dict[str, Any]], *, kind: str) -> str:
    units = metrics.PARAMETER_UNITS if kind != "errors" else metrics.ERROR_UNITS
    head = "".join(f"<th>{p} ({u})</th>" for p, u in zip(PARAMETER_NAMES, units))
    extra_head = ""
    if kind == "errors":
        extra_head = "<th>rotation (deg)</th><th>translation (cm)</th>"
    if kind == "uncertainty":
        extra_head = "<th>source</th>"
    lines = [f'<table id="{table_id}"><tr><th class="name">configuration</th>{head}{extra_head}</tr>']
    for r in rows:
        cls = {"ground truth": "truth", "initial": "initial"}.get(r["config"], "")
        cells = []
        for i, p in enumerate(PARAMETER_NAMES):
            digits = 3 if kind == "errors" else _DIGITS[metrics.PARAMETER_UNITS[i]]
            if kind == "uncertainty" and metrics.PARAMETER_UNITS[i] == "m":
                digits = 4
            cell = _num(r[p], digits)
            if kind == "uncertainty" and p in r.get("poorly_constrained", []):
                cell = cell.replace("<td ", '<td class="lvl-poor" ', 1)
            cells.append(cell)
        if kind == "errors":
            cells += [_num(r["rotation_deg"], 3), _num(r["translation_cm"], 2)]
        if kind == "uncertainty":
            cells.append(f'<td class="name">{html.escape(r["source"])}</td>')
        lines.append(f'<tr class="{cls}" data-config="{html.escape(r["config"])}">'
                     f'<td class="name">{html.escape(r["config"])}</td>{"".join(cells)}</tr>')
    lines.append("</table>")
    return "\n".join(lines)


def _generic_table(table_id: str, rows: list[dict[str, Any]], columns: list[tuple[str, str, int]]) -> str:
    head = "".join(f'<th class="{"name" if d < 0 else ""}">{html.escape(label)}</th>' for _, label, d in columns)
    out = [f'<table id="{table_id}"><tr>{head}</tr>']
    for r in rows:
        cells = []
        for key, _, digits in columns:
            v = r[key]
            if digits < 0 or isinstance(v, (str, bool)):
                cells.append(f'<td class="name">{html.escape(str(v))}</td>')
            elif isinstance(v, (int, np.integer)) and digits == 0:
                cells.append(f'<td data-value="{int(v)}">{int(v)}</td>')
            else:
                cells.append(_num(float(v), digits))
        out.append(f"<tr>{''.join(cells)}</tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(figures: Mapping[str, bytes], key: str, alt: str, status: Mapping[str, str] | None = None) -> str:
    """The figure, and below it in words why it is empty when its data does not apply to this run."""
    data = base64.b64encode(figures[key]).decode("ascii")
    why = (status or {}).get(key, "drawn")
    note = "" if why == "drawn" else f'<p class="muted" id="why-{key}">Not drawn: {html.escape(why)}.</p>'
    return f'<img class="figure" id="img-{key}" alt="{html.escape(alt)}" src="data:image/png;base64,{data}">{note}'


def _section(sid: str, title: str, body: str) -> str:
    return f'<section id="{sid}">\n<h2>{html.escape(title)}</h2>\n{body}\n</section>'


def _headline(inp: ReportInput, primary: str, tables: Mapping[str, Any]) -> str:
    p = metrics.parameters_of(inp.results[primary].T_radar_lidar)
    cards = [(f"{n} ({u})", f"{v:.3f}" if u == "deg" else f"{v:.4f}")
             for n, u, v in zip(PARAMETER_NAMES, metrics.PARAMETER_UNITS, p)]
    if tables["errors"]:
        e = next(r for r in tables["errors"] if r["config"] == primary)
        cards.append(("rotation error vs truth", f"{e['rotation_deg']:.3f}°"))
        cards.append(("translation error vs truth", f"{e['translation_cm']:.2f} cm"))
    rep = next((r for r in tables["reprojection"] if r["config"] == primary), None)
    if rep is not None:
        cards.append(("median reprojection error", f"{rep['median_cm']:.2f} cm"))
    body = "".join(f'<div class="card"><div class="k">{html.escape(k)}</div><div class="v">{html.escape(v)}</div></div>'
                   for k, v in cards)
    return f'<p>T_radar_lidar of <b>{html.escape(primary)}</b> (maps lidar points into the radar frame):</p>' \
           f'<div class="headline">{body}</div>'


def _summary_sections(inp: ReportInput, primary: str, t: Mapping[str, Any], figs: Mapping[str, bytes]) -> list[str]:
    """The title, the source and the summary."""
    parts = [f"<h1>{html.escape(inp.title)}</h1>",
             f'<p class="muted">{html.escape(inp.source)} · generated {t["generated_utc"]} UTC</p>']
    summary = _headline(inp, primary, t)
    if inp.notes:
        summary += "<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in inp.notes) + "</ul>"
    parts.append(_section("summary", "Summary", summary))

    return parts


def _table1_sections(t: Mapping[str, Any]) -> list[str]:
    """Table I: values, errors against the truth, uncertainty."""
    parts: list[str] = []
    tbl = "<p>Euler angles R = Rz(yaw) Ry(pitch) Rx(roll) in degrees, translation in metres, of T_radar_lidar " \
          "(the paper's Table I; θx = roll, θy = pitch, θz = yaw).</p>" + _table_html("table1-values", t["values"], kind="values")
    if t["errors"]:
        tbl += "<h3>Error against the ground truth (estimate minus truth; degrees and centimetres)</h3>"
        tbl += _table_html("table1-errors", t["errors"], kind="errors")
    else:
        tbl += '<p class="muted">No ground truth for this dataset, so no errors: judge by the uncertainty and the figures.</p>'
    if t["uncertainty"]:
        tbl += "<h3>Uncertainty: one standard deviation per parameter (degrees and metres)</h3>"
        tbl += _table_html("table1-uncertainty", t["uncertainty"], kind="uncertainty")
    else:
        tbl += '<p class="muted">No result carries an uncertainty (no Monte Carlo or curvature estimate).</p>'
    parts.append(_section("table-1", "Table I: calibration results", tbl))

    return parts


def _verdict_sections(t: Mapping[str, Any]) -> list[str]:
    """The verdict per parameter and what to collect next."""
    parts: list[str] = []
    v = t["verdict"]
    level_cells = "".join(f'<td class="lvl-{v["levels"][p]}">{p}: {v["levels"][p]}</td>'
                          for p in PARAMETER_NAMES if p in v["levels"])
    vb = f"<p>Configuration <b>{html.escape(v['config'])}</b>.</p>"
    if level_cells:
        vb += f'<table id="verdict-levels"><tr>{level_cells}</tr></table>'
    vb += '<ul class="verdict">' + "".join(f"<li>{html.escape(s)}</li>" for s in v["lines"]) + "</ul>"
    if v["advice"]:
        vb += "<h3>What data to collect next</h3><ul class=\"verdict\">" + \
              "".join(f"<li>{html.escape(s)}</li>" for s in v["advice"]) + "</ul>"
    if v["warnings"]:
        vb += '<ul class="warn">' + "".join(f"<li>{html.escape(s)}</li>" for s in v["warnings"]) + "</ul>"
    parts.append(_section("verdict", "Verdict: how far to trust this calibration", vb))

    return parts


def _reprojection_sections(t: Mapping[str, Any], figs: Mapping[str, bytes]) -> list[str]:
    """Figs 6 and 7: reprojection error and the elevation bounds."""
    parts: list[str] = []
    rep_cols = [("config", "configuration", -1), ("count", "n", 0), ("mean_cm", "mean (cm)", 2),
                ("median_cm", "median (cm)", 2), ("rms_cm", "RMS (cm)", 2), ("p95_cm", "95% (cm)", 2),
                ("max_cm", "max (cm)", 2)]
    f6 = _img(figs, "fig-6", "Fig. 6 reprojection error histograms", t["figures"])
    if t["reprojection"]:
        f6 += _generic_table("reprojection-stats", t["reprojection"], rep_cols)
    parts.append(_section("fig-6", "Fig. 6: reprojection error in the radar frame", f6))

    f7 = ("<p>Lidar target centres taken into the radar frame by each extrinsic. The radar can only have seen a "
          "target whose sphere (circumradius r) the beam reaches: red dashed, the paper's bound for a zero-width ray, "
          "|elevation| ≤ asin(r/R); orange dotted, the beam-aware bound with half the elevation beamwidth added.</p>")
    f7 += _img(figs, "fig-7", "Fig. 7 elevation against range", t["figures"])
    if t["reprojection"]:
        f7 += _generic_table("elevation-counts", t["reprojection"],
                             [("config", "configuration", -1), ("count", "n", 0),
                              ("outside_ray_bound", "outside ray bound", 0),
                              ("outside_beam_bound", "outside beam-aware bound", 0)])
    parts.append(_section("fig-7", "Fig. 7: target centres against the elevation bounds", f7))
    return parts


def _figure_sections(inp: ReportInput, t: Mapping[str, Any], figs: Mapping[str, bytes]) -> list[str]:
    """Figs 8-10, the learnt elevation pattern, loss curves and the overlay."""
    parts: list[str] = []
    parts.append(_section("fig-8", "Fig. 8: Monte Carlo over subsamples",
                          "<p>Each box: the parameter over the Monte Carlo runs of one configuration (random subsamples "
                          "of the observations, same initial guess); black line the ground truth where known. The paper's "
                          "robustness figure: the spread of fits on part of the data, not the full fit's uncertainty "
                          "(the verdict's comes from the jackknife over targets).</p>"
                          + _img(figs, "fig-8", "Fig. 8 Monte Carlo boxplots", t["figures"])))
    parts.append(_section("fig-9", "Fig. 9: MLP regression of radar energy around the targets",
                          _img(figs, "fig-9", "Fig. 9 MLP regression examples", t["figures"])))
    parts.append(_section("fig-10", "Fig. 10: regression error with and without positional encoding",
                          "<p>Per energy sample the regression used, |predicted − measured| energy of the calibration's "
                          "MLP (the paper's positional encoding) and of a second MLP of the same size fitted to the same "
                          "samples on raw target-frame positions and directions, the extrinsic held at the estimate; "
                          "dashed lines their medians, the legend each network's iterations. With the default single "
                          "frequency a raw network given as many iterations fits as well (measured: "
                          "radcal.calib.optimize.WITHOUT_PE_ITERATIONS), so the gap shows how much faster the "
                          "encoding fits.</p>"
                          + _img(figs, "fig-10", "Fig. 10 regression error histograms", t["figures"])))
    parts.append(_section("elevation-pattern", "Radar elevation pattern: learnt vs true",
                          "<p>The two-way elevation pattern of the radar (dB, peak 0) that the <code>energy</code> "
                          "configuration fitted beside the extrinsic; dashed, the simulator's true pattern when the "
                          "problem is simulated; grey dots, each observation's peak energy corrected for range and "
                          "amplitude, placed at its elevation under the estimate. Good: the learnt curve follows the dots "
                          "and (simulated) the true curve in the main lobe.</p>"
                          + _img(figs, "elevation-pattern", "radar elevation pattern, learnt and true", t["figures"])))
    parts.append(_section("loss-curves", "Loss curves", _img(figs, "loss-curves", "loss curves", t["figures"])))
    parts.append(_section("overlay", "Radar over lidar: initial guess against the calibration",
                          "<p>Radar cells around every target (colour: energy) and the radar's target centres (red rings) "
                          "taken into the lidar frame, with the lidar target spheres (black). Bird's-eye view above, side view (horizontal distance "
                          "against height) below: with a good extrinsic the returns sit on the targets in both.</p>"
                          + _img(figs, "overlay", "radar over lidar overlay", t["figures"])))
    from radcal.evaluate.plots_targets import targets_section_html  # matplotlib: lazy, like the other figures

    parts.append(_section("target-fits", "Targets: lidar points against the fitted plates", targets_section_html(inp.source)))
    return parts


def _residual_sections(primary: str, t: Mapping[str, Any]) -> list[str]:
    """The worst and the rejected observations."""
    parts: list[str] = []
    res_cols = [("rank", "#", 0), ("obs_id", "obs", 0), ("scene", "scene", -1), ("stop", "stop", 0),
                ("target", "target", 0), ("range_m", "range (m)", 2), ("azimuth_deg", "azimuth (deg)", 2),
                ("range_residual_cm", "range res. (cm)", 2), ("azimuth_residual_deg", "azimuth res. (deg)", 3),
                ("error_cm", "error (cm)", 2), ("elevation_deg", "elevation (deg)", 2),
                ("outside_beam_bound", "outside beam", -1), ("robust_z", "robust z", 1), ("rejected", "rejected", -1)]
    if t["residuals"]:
        rb = (f"<p>The {len(t['residuals'])} observations with the largest reprojection error under "
              f"<b>{html.escape(primary)}</b>; a robust z above 3.5 marks an observation worth checking.</p>"
              + _generic_table("residual-table", t["residuals"], res_cols))
    else:
        rb = '<p class="muted">not available for this run (no observations).</p>'
    if t.get("rejected"):
        rej_cols = [("obs_id", "obs", 0), ("scene", "scene", -1), ("stop", "stop", 0), ("target", "target", 0),
                    ("robust_z", "robust z", 1), ("reason", "why rejected", -1)]
        rb += (f'<h3>Rejected observations</h3><p class="warn">{len(t["rejected"])} observations were left out of '
               f"<b>{html.escape(primary)}</b>'s fit as outliers (the fit was repeated without them); check them "
               "for a wrong association, a multipath ghost or a target that moved.</p>"
               + _generic_table("rejected-table", t["rejected"], rej_cols))
    parts.append(_section("residuals", "Worst observations", rb))
    return parts


def _provenance_sections(t: Mapping[str, Any]) -> list[str]:
    """How each configuration ran."""
    parts: list[str] = []
    prov = "<ul>" + "".join(
        f"<li><b>{html.escape(n)}</b>: {r['iterations']} iterations, converged {r['converged']}, "
        f"{r['elapsed_s']:.1f} s, {r['monte_carlo_runs']} Monte Carlo runs"
        + (f", file {html.escape(t['result_files'].get(n, ''))}" if t["result_files"].get(n) else "") + "</li>"
        for n, r in t["runs"].items()) + "</ul>"
    parts.append(_section("provenance", "Runs", prov))
    return parts


def _html(inp: ReportInput, primary: str, t: Mapping[str, Any], figs: Mapping[str, bytes]) -> str:
    parts = [*_summary_sections(inp, primary, t, figs), *_table1_sections(t), *_verdict_sections(t),
             *_reprojection_sections(t, figs), *_figure_sections(inp, t, figs), *_residual_sections(primary, t),
             *_provenance_sections(t)]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(inp.title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")
