from __future__ import annotations

import json
from html.parser import HTMLParser
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from radcal.errors import PipelineError
from radcal.evaluate import metrics
from radcal.evaluate.report import SECTION_IDS, ReportInput, build_report, write_report
from radcal.evaluate.run_folder import load_run
from radcal.io.problem import write_problem
from radcal.io.result import read_results_json, write_result
from radcal.types import PARAMETER_NAMES


class _Page(HTMLParser):
    """Sections, images and numeric table cells (by table id and row config) of a report page."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.images: list[dict[str, str]] = []
        self.cells: dict[str, list[tuple[str, list[float]]]] = {}
        self._table: str | None = None
        self._row: tuple[str, list[float]] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a["id"])
        elif tag == "img":
            self.images.append(a)
        elif tag == "table":
            self._table = a.get("id")
            self.cells[self._table] = []
        elif tag == "tr" and self._table:
            self._row = (a.get("data-config", ""), [])
            self.cells[self._table].append(self._row)
        elif tag == "td" and self._row is not None and "data-value" in a:
            self._row[1].append(float(a["data-value"]))

    def handle_endtag(self, tag):
        if tag == "table":
            self._table = None
            self._row = None


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, small_problem, small_results) -> Path:
    """A small run folder: the problem and one result.json per configuration."""
    root = tmp_path_factory.mktemp("run")
    write_problem(small_problem, root / "problem")
    for name, res in small_results.items():
        write_result(res, root / "calibrate" / name.replace("+", "_"), exports=False)
    return root


@pytest.fixture(scope="module")
def written(run_dir, tmp_path_factory):
    report = build_report(load_run(run_dir))
    out = tmp_path_factory.mktemp("out") / "report.html"
    paths = write_report(report, out)
    page = _Page()
    page.feed(paths["html"].read_text())
    return report, paths, page


def test_every_section_is_present_in_order(written):
    _, _, page = written
    assert page.sections == list(SECTION_IDS)


def test_every_figure_is_a_non_empty_png(written):
    report, _, page = written
    assert len(page.images) == 8
    for img in page.images:
        import base64

        assert img["src"].startswith("data:image/png;base64,")
        png = Image.open(BytesIO(base64.b64decode(img["src"].split(",", 1)[1])))
        assert png.size[0] > 300 and png.size[1] > 200
        pixels = np.asarray(png.convert("L"))
        assert pixels.std() > 5, f"{img['id']} is blank"


def test_table_numbers_equal_result_json(written, run_dir):
    _, paths, page = written
    results = {}
    for path in run_dir.glob("calibrate/*/result.json"):
        results.update(read_results_json(path))
    rows = dict(page.cells["table1-values"][1:])
    raw = {json.loads(p.read_text())["loss"]: json.loads(p.read_text()) for p in run_dir.glob("calibrate/*/result.json")}
    for name, doc in raw.items():
        expected = metrics.parameters_of(np.array(doc["T_radar_lidar"]))
        np.testing.assert_array_equal(rows[name], expected)
        std = dict(page.cells["table1-uncertainty"][1:])[name]
        np.testing.assert_array_equal(std, [doc["uncertainty"]["std"][p] for p in PARAMETER_NAMES])
    np.testing.assert_array_equal(rows["initial"], metrics.parameters_of(np.array(doc["T_radar_lidar_initial"])))
    # report.json and report.csv carry the same numbers
    tables = json.loads(paths["json"].read_text())
    for r in tables["values"]:
        np.testing.assert_array_equal([r[p] for p in PARAMETER_NAMES], rows[r["config"]])
    csv_rows = [line.split(",") for line in paths["csv"].read_text().splitlines()[1:]]
    for row in csv_rows:
        if row[0] == "value":
            np.testing.assert_array_equal([float(v) for v in row[2:8]], rows[row[1]])


def test_errors_against_ground_truth_and_residual_ranking(written, small_problem, run_dir):
    report, _, page = written
    errors = dict(page.cells["table1-errors"][1:])
    doc = json.loads((run_dir / "calibrate" / "rep" / "result.json").read_text())
    e = metrics.parameter_errors(np.array(doc["T_radar_lidar"]), small_problem.T_radar_lidar_true)
    np.testing.assert_allclose(errors["rep"][:6], e.per_axis, atol=1e-9)
    np.testing.assert_allclose(errors["rep"][:6], [0.9, 3.5, 0.05, 0.4, -0.3, 3.0], atol=1e-6)  # the fabricated offsets
    res = report.tables["residuals"]
    errs = [r["error_cm"] for r in res]
    assert errs == sorted(errs, reverse=True) and len(res) == 15
    primary = json.loads((run_dir / "calibrate" / "mlp_ray" / "result.json").read_text())
    worst = int(np.argmax(metrics.result_reprojection_error_m(
        read_results_json(run_dir / "calibrate" / "mlp_ray" / "result.json")["mlp+ray"], small_problem)))
    assert res[0]["obs_id"] == primary["obs_id"][worst]
    assert res[0]["range_residual_cm"] == pytest.approx(primary["residual_range_m"][worst] * 100)


def test_verdict_names_weak_and_strong_parameters(written):
    report, _, _ = written
    v = report.tables["verdict"]
    assert v["config"] == "mlp+ray"
    assert v["levels"]["yaw"] == "good" and v["levels"]["x"] == "good"
    text = " ".join(v["lines"] + v["advice"])
    assert "Well constrained" in text


def test_verdict_says_what_to_collect_when_pitch_is_weak(small_problem, small_results):
    report = build_report(ReportInput(results={"rep": small_results["rep"]}, problem=small_problem))
    v = report.tables["verdict"]
    assert v["levels"]["roll"] == "poor"
    assert any("heights" in a and "beam" in a for a in v["advice"])
    assert report.tables["errors"] == []  # no truth given, no error table
    assert "table1-errors" not in report.html


def test_figures_without_data_say_not_available(small_problem, small_results):
    from dataclasses import replace

    bare = replace(small_results["rep"], monte_carlo=None, uncertainty=None, extras={}, loss_curves={})
    report = build_report(ReportInput(results={"rep": bare}, problem=small_problem))
    assert "carries no uncertainty" in " ".join(report.tables["verdict"]["lines"])
    for key in ("fig-8", "fig-9", "fig-10", "elevation-pattern", "loss-curves"):
        assert len(report.figures[key]) > 1000


def test_a_run_folder_without_results_is_a_clear_error(tmp_path):
    with pytest.raises(PipelineError, match="no result.json in this run folder"):
        load_run(tmp_path)
    with pytest.raises(PipelineError, match="run folder not found"):
        load_run(tmp_path / "missing")


def test_result_json_round_trip(small_results, tmp_path):
    res = small_results["mlp"]
    path = write_result(res, tmp_path, exports=False)
    back = read_results_json(path)["mlp"]
    np.testing.assert_array_equal(back.T_radar_lidar, res.T_radar_lidar)
    np.testing.assert_array_equal(back.monte_carlo, res.monte_carlo)
    np.testing.assert_array_equal(back.uncertainty.std, res.uncertainty.std)
    assert back.extras["regression_error"].keys() == res.extras["regression_error"].keys()


def test_a_nan_final_loss_reads_back_as_nan(small_results, tmp_path):
    """energy's fallback has no energy noise (NaN, written as null): the report must still read it."""
    from dataclasses import replace

    res = replace(small_results["rep"], final_losses={"rep": 0.5, "energy_std_db": float("nan")})
    back = read_results_json(write_result(res, tmp_path, exports=False))["rep"]
    assert back.final_losses["rep"] == 0.5 and np.isnan(back.final_losses["energy_std_db"])
