from __future__ import annotations

import numpy as np
import pytest

from radcal.antenna import PatternSpec, two_way_gain_db
from radcal.errors import ConfigError
from radcal.io.elevation_pattern import (
    ElevationPattern,
    mean_pattern,
    pattern_from_extras,
    read_elevation_pattern,
    write_elevation_pattern,
)


def _sinc() -> ElevationPattern:
    el = np.linspace(-10.0, 10.0, 401)
    return ElevationPattern(el, two_way_gain_db(PatternSpec(kind="sinc", beamwidth_deg=1.8), np.radians(el)))


def test_a_written_pattern_reads_back_exactly(tmp_path):
    pattern = _sinc()
    path = write_elevation_pattern(tmp_path / "beam.csv", pattern, comment="Navtech CIR, learnt\nsecond line")
    back = read_elevation_pattern(path)
    np.testing.assert_array_equal(back.elevation_deg, pattern.elevation_deg)
    np.testing.assert_array_equal(back.gain_db, pattern.gain_db - pattern.gain_db.max())
    assert path.read_text().splitlines()[:3] == ["# Navtech CIR, learnt", "# second line", "elevation_deg,two_way_gain_db"]


def test_a_one_way_datasheet_pattern_is_doubled_and_its_peak_set_to_zero(tmp_path):
    path = tmp_path / "one_way.csv"
    path.write_text("elevation_deg,one_way_gain_db\n-3,-15\n-1,-4\n0,3\n1,-3\n3,-12\n")
    back = read_elevation_pattern(path)
    np.testing.assert_allclose(back.gain_db, [-36.0, -14.0, 0.0, -12.0, -30.0])
    np.testing.assert_allclose(back.at(np.array([0.5, -10.0])), [-6.0, -36.0])


@pytest.mark.parametrize("text, message", [
    ("el,gain\n0,0\n", "elevation pattern header is 'el,gain', expected 'elevation_deg,two_way_gain_db' or "
                       "'elevation_deg,one_way_gain_db'"),
    ("elevation_deg,two_way_gain_db\n-2,-10\n-1,x\n0,0\n1,-3\n2,-10\n", "line 3: expected two numbers "
                                                                        "'elevation_deg,gain_db', got '-1,x'"),
    ("elevation_deg,two_way_gain_db\n-2,-10\n-1,nan\n0,0\n1,-3\n2,-10\n", "line 3: NaN or infinite value"),
    ("elevation_deg,two_way_gain_db\n-2,-10\n0,0\n2,-10\n", "elevation pattern has 3 rows (need at least 5)"),
    ("elevation_deg,two_way_gain_db\n-2,-10\n-1,-3\n-1,0\n1,-3\n2,-10\n",
     "line 4: elevation_deg must increase (-1 after -1)"),
    ("elevation_deg,two_way_gain_db\n-2,-1\n-1,-0.5\n0,0\n1,-3\n2,-10\n",
     "elevation pattern does not fall 3 dB below its peak (0 deg) on both sides: it must span the main lobe"),
    ("# only a comment\n", "elevation pattern file is empty (expected the header 'elevation_deg,two_way_gain_db')"),
])  # fmt: skip
def test_a_bad_pattern_file_gives_one_line_naming_the_file(tmp_path, text, message):
    path = tmp_path / "beam.csv"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        read_elevation_pattern(path)
    assert str(exc.value) == f"{path}: {message}"


def test_a_missing_pattern_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.csv: elevation pattern file not found$"):
        read_elevation_pattern(tmp_path / "nope.csv")


def test_a_results_learnt_pattern_becomes_a_pattern_and_a_result_without_one_is_refused():
    p = pattern_from_extras({"elevation_deg": [-1.0, 0.0, 1.0], "gain_db": [-5.0, 1.0, -4.0], "source": "learnt"})
    np.testing.assert_allclose(p.gain_db, [-6.0, 0.0, -5.0])
    with pytest.raises(ConfigError, match="the result holds no learnt elevation pattern"):
        pattern_from_extras(None, "result.json")


def test_the_mean_of_learnt_patterns_is_their_mean_in_db_where_they_all_reach_peak_zero():
    a = ElevationPattern(np.array([-2.0, -1.0, 0.0, 1.0, 2.0]), np.array([-20.0, -6.0, 0.0, -6.0, -20.0]))
    b = ElevationPattern(np.array([-1.5, -0.5, 0.5, 1.5, 2.5]), np.array([-12.0, -2.0, -2.0, -12.0, -30.0]))
    m = mean_pattern([a, b])
    np.testing.assert_array_equal(m.elevation_deg, [-1.0, 0.0, 1.0, 2.0])
    raw = np.array([(-6.0 - 7.0) / 2, (0.0 - 2.0) / 2, (-6.0 - 7.0) / 2, (-20.0 - 21.0) / 2])
    np.testing.assert_allclose(m.gain_db, raw - raw.max())
