"""The RCS table of docs/target.md is the one docs/gen_rcs_table.py computes from the simulator's formula."""

from __future__ import annotations

import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_target_md_holds_the_computed_table(docs_script) -> None:
    assert docs_script("gen_rcs_table").rcs_table_markdown() in (ROOT / "docs" / "target.md").read_text(encoding="utf-8")


def test_rcs_formula_by_hand(docs_script) -> None:
    # a = 0.2 m at 76.5 GHz: 4 pi a^4 / (3 lambda^2), lambda = c / f
    lam = 299_792_458.0 / 76.5e9
    rows = docs_script("gen_rcs_table").rcs_rows()
    a, side, _, s76, _, s77, _ = rows[2]
    assert a == 0.2 and math.isclose(side, 0.2828427, rel_tol=1e-6)
    assert s76 < 4 * math.pi * a**4 / (3 * lam**2) < s77
    assert 420 < s76 < 440
