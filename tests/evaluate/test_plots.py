"""The report's MLP-regression and elevation-pattern figures: what they draw, and the report sections that hold them."""

from __future__ import annotations

import base64
import re
import sys
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))

from energy_factory import make_energy_problem  # noqa: E402

from radcal.calib import calibrate  # noqa: E402
from radcal.config import CalibConfig  # noqa: E402
from radcal.evaluate import plots  # noqa: E402
from radcal.evaluate.report import ReportInput, build_report  # noqa: E402


def _section_png(html: str, sid: str) -> np.ndarray:
    """The grey pixels of the one image inside section `sid` of a report page."""
    body = re.search(rf'<section id="{sid}">(.*?)</section>', html, re.S)
    assert body is not None, f"no section {sid}"
    srcs = re.findall(r'src="data:image/png;base64,([^"]+)"', body.group(1))
    assert len(srcs) == 1
    return np.asarray(Image.open(BytesIO(base64.b64decode(srcs[0]))).convert("L"))


@pytest.fixture(scope="module")
def energy_run():
    """A real `energy` calibration of a small simulated problem that knows its true beam (about 2 s)."""
    problem = make_energy_problem(1, "gaussian")
    return problem, calibrate(problem, CalibConfig(loss="energy"))


def test_fig_10_draws_both_histograms_with_their_medians():
    rng = np.random.default_rng(0)
    errors = {"with_pe": rng.normal(0, 2, 500), "without_pe": rng.normal(0, 8, 500)}
    fig, ax = plots.new_figure()
    plots.plot_regression_error_histograms(ax[0, 0], errors, iterations={"with_pe": 500, "without_pe": 100})
    medians = sorted(line.get_xdata()[0] for line in ax[0, 0].lines)
    np.testing.assert_allclose(medians, sorted(np.median(np.abs(v)) for v in errors.values()))
    labels = [t.get_text() for t in ax[0, 0].get_legend().get_texts()]
    assert labels[0].startswith("with positional encoding, 500 it.: median ")
    assert labels[1].startswith("without positional encoding, 100 it.: median ")
    plots.figure_png(fig)


def test_the_elevation_pattern_draws_the_truth_only_when_the_result_has_it(energy_run):
    _, result = energy_run
    pattern = result.extras["elevation_pattern"]
    assert "true_gain_db" in pattern
    fig, ax = plots.new_figure()
    plots.plot_elevation_pattern(ax[0, 0], pattern)
    labels = [t.get_text() for t in ax[0, 0].get_legend().get_texts()]
    assert sorted(labels) == ["learnt (energy)", "observations (peak energy)", "true (simulator)"]
    learnt = next(line for line in ax[0, 0].lines if line.get_label() == "learnt (energy)")
    np.testing.assert_array_equal(learnt.get_ydata(), pattern["gain_db"])
    plots.figure_png(fig)

    fig, ax = plots.new_figure()
    plots.plot_elevation_pattern(ax[0, 0], {k: v for k, v in pattern.items() if k != "true_gain_db"})
    assert sorted(t.get_text() for t in ax[0, 0].get_legend().get_texts()) == ["learnt (energy)",
                                                                              "observations (peak energy)"]
    plots.figure_png(fig)

    # a given pattern (calib.energy.elevation_pattern_file) is drawn as given and says which file
    fig, ax = plots.new_figure()
    plots.plot_elevation_pattern(ax[0, 0], {**pattern, "source": "given: beam.csv, held fixed"})
    assert "given (energy)" in [t.get_text() for t in ax[0, 0].get_legend().get_texts()]
    assert "pattern given: beam.csv, held fixed" in [t.get_text() for t in ax[0, 0].texts]
    plots.figure_png(fig)


def test_the_report_holds_the_elevation_pattern_and_fig_10(energy_run):
    problem, result = energy_run
    rng = np.random.default_rng(1)
    n = 200
    mlp = result.__class__(**{**result.__dict__, "loss": "mlp", "extras": {
        "regression_error": {"with_pe": rng.normal(0, 2, n).tolist(), "without_pe": rng.normal(0, 7, n).tolist()},
        "regression_iterations": {"with_pe": 500, "without_pe": 100}}})
    report = build_report(ReportInput(results={"energy": result, "mlp": mlp}, problem=problem,
                                      T_radar_lidar_true=problem.T_radar_lidar_true))
    assert "Radar elevation pattern: learnt vs true" in report.html
    for sid in ("elevation-pattern", "fig-10"):
        pixels = _section_png(report.html, sid)
        assert pixels.shape[1] > 300 and pixels.shape[0] > 200
        assert pixels.std() > 5, f"{sid} is blank"
    # without an energy result the section says so rather than drawing an empty axes
    bare = build_report(ReportInput(results={"mlp": mlp}, problem=problem))
    assert _section_png(bare.html, "elevation-pattern").std() > 5


def test_fig_9_names_its_abscissa():
    examples = [{"obs_id": k, "distance_m": [0.1, 0.3, 0.5], "measured": [90.0, 40.0, 5.0], "predicted": [88.0, 42.0, 6.0]}
                for k in range(2)]
    fig, ax = plots.new_figure()
    plots.plot_regression_examples(ax[0, 0], examples)
    assert ax[0, 0].get_xlabel() == "distance from the radar's target centre (m), one group per target"
    plots.figure_png(fig)
    fig, ax = plots.new_figure()
    plots.plot_regression_examples(ax[0, 0], [{k: v for k, v in e.items() if k != "distance_m"} for e in examples])
    assert ax[0, 0].get_xlabel() == "samples around each target (ordered)"
    plots.figure_png(fig)
