"""The calibration report: one self-contained HTML page (figures as base64 PNG) plus report.csv and report.json.

`build_report(ReportInput) -> Report` computes every table and figure from the results and the
problem; `write_report(report, html_path)` writes the three files atomically. `load_run(run_dir)`
gathers a ReportInput from a run folder (every result.json under it, its problem, ground truth).

Sections (their HTML ids are SECTION_IDS): summary, Table I (initial guess, every
configuration, ground truth and per-axis errors when known, uncertainty per parameter), the
verdict, Fig. 6 reprojection-error histograms, Fig. 7 elevation against range with both bounds,
Fig. 8 Monte Carlo boxplots, Fig. 9 and 10 (MLP regression, from the result's extras), the radar
elevation pattern the `energy` configuration learnt (against the simulator's true one), loss
curves, the radar-over-lidar overlay, and the per-observation residual ranking.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from radcal.evaluate.applicable import figure_status
from radcal.evaluate.report_figures import _figures, overlay_data
from radcal.evaluate.report_html import _html
from radcal.evaluate.report_input import (
    PRIMARY_PREFERENCE,
    SECTION_IDS,
    WORST_ROWS,
    OverlayScene,
    Report,
    ReportInput,
    choose_primary,
)
from radcal.evaluate.report_tables import rejected_table, reprojection_table, residual_table, table_one
from radcal.evaluate.verdict import (
    LIMIT_GOOD,
    LIMIT_POOR,
    SOURCE_LIMITS,
    STD_GOOD,
    STD_POOR,
    VERDICT_SOURCES,
    parameter_level,
    stated_limit,
    verdict,
    verdict_uncertainty,
)
from radcal.io.atomic import write_text_atomic
from radcal.types import PARAMETER_NAMES

# The report's parts live in report_input, report_tables, verdict, report_figures and report_html;
# their public names are importable from here as before.
__all__ = [
    "SECTION_IDS",
    "PRIMARY_PREFERENCE",
    "WORST_ROWS",
    "OverlayScene",
    "ReportInput",
    "Report",
    "choose_primary",
    "table_one",
    "reprojection_table",
    "residual_table",
    "rejected_table",
    "LIMIT_GOOD",
    "LIMIT_POOR",
    "STD_GOOD",
    "STD_POOR",
    "stated_limit",
    "parameter_level",
    "VERDICT_SOURCES",
    "SOURCE_LIMITS",
    "verdict_uncertainty",
    "verdict",
    "overlay_data",
    "build_report",
    "write_report",
]


def build_report(inp: ReportInput) -> Report:
    """Every table and figure of the report, and the HTML page that holds them."""
    if not inp.results:
        raise ValueError("a report needs at least one calibration result")
    primary = choose_primary(inp.results, inp.primary)
    tables: dict[str, Any] = {"title": inp.title, "source": inp.source, "primary": primary,
                              "generated_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
                              "notes": list(inp.notes), "result_files": dict(inp.result_files)}
    tables.update(table_one(inp))
    tables["reprojection"] = reprojection_table(inp)
    tables["residuals"] = residual_table(inp, primary)
    tables["rejected"] = rejected_table(inp, primary)
    tables["verdict"] = verdict(inp, primary)
    tables["runs"] = {n: {"iterations": int(r.iterations), "converged": bool(r.converged),
                          "elapsed_s": float(r.elapsed_s), "final_losses": dict(r.final_losses),
                          "monte_carlo_runs": 0 if r.monte_carlo is None else int(len(r.monte_carlo)),
                          "warnings": list(r.warnings)} for n, r in inp.results.items()}
    tables["figures"] = figure_status(inp, primary)
    figures = _figures(inp, primary)
    page = _html(inp, primary, tables, figures)
    return Report(html=page, tables=tables, figures=figures, csv_text=_csv(tables))


def _csv(t: Mapping[str, Any]) -> str:
    """Table I as one long CSV: one row per (table, configuration), the six parameters as columns."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "config", *PARAMETER_NAMES, "units"])
    for r in t["values"]:
        w.writerow(["value", r["config"], *[repr(r[p]) for p in PARAMETER_NAMES], "deg,deg,deg,m,m,m"])
    for r in t["errors"]:
        w.writerow(["error", r["config"], *[repr(r[p]) for p in PARAMETER_NAMES], "deg,deg,deg,cm,cm,cm"])
    for r in t["uncertainty"]:
        w.writerow(["std", r["config"], *[repr(r[p]) for p in PARAMETER_NAMES], "deg,deg,deg,m,m,m"])
        w.writerow(["ci95_low", r["config"], *[repr(r["ci95_low"][p]) for p in PARAMETER_NAMES], "deg,deg,deg,m,m,m"])
        w.writerow(["ci95_high", r["config"], *[repr(r["ci95_high"][p]) for p in PARAMETER_NAMES], "deg,deg,deg,m,m,m"])
    return buf.getvalue()


def write_report(report: Report, html_path: str | Path) -> dict[str, Path]:
    """Write the HTML page and, beside it, its tables as <stem>.csv and <stem>.json (each atomically).

    The HTML goes last, so a report.html next to its CSV and JSON means all three are complete.
    """
    from radcal.io.outputs import open_output_file

    html_path = Path(html_path)
    open_output_file(html_path)  # the report's files go on its folder's manifest (radcal.io.outputs)
    paths = {"html": html_path, "csv": html_path.with_suffix(".csv"), "json": html_path.with_suffix(".json")}
    write_text_atomic(paths["csv"], report.csv_text)
    write_text_atomic(paths["json"], report.json_text)
    write_text_atomic(paths["html"], report.html)
    return paths
