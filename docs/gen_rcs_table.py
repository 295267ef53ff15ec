"""Print the RCS table of docs/target.md from radcal.sim.targets (the formula the simulator uses).

    .venv/bin/python docs/gen_rcs_table.py

tests/docs/test_target_table.py checks the table in docs/target.md against rcs_table_markdown().
"""

from __future__ import annotations

import math

from radcal.sim.targets import trihedral_peak_rcs_m2

CIRCUMRADII_M = (0.10, 0.15, 0.20, 0.25, 0.30)
FREQUENCIES_HZ = (76e9, 77e9)


def rcs_rows() -> list[tuple[float, float, float, float, float, float, float]]:
    """(a, plate side, tip-to-tip, sigma at 76 GHz, dBsm, sigma at 77 GHz, dBsm) per circumradius a."""
    rows = []
    for a in CIRCUMRADII_M:
        s76, s77 = (trihedral_peak_rcs_m2(a, f) for f in FREQUENCIES_HZ)
        rows.append((a, a * math.sqrt(2.0), 2 * a, s76, 10 * math.log10(s76), s77, 10 * math.log10(s77)))
    return rows


def rcs_table_markdown() -> str:
    lines = [
        "| circumradius a (`circumradius_m`) | plate side a·√2 | tip to tip 2a | σ at 76 GHz | | σ at 77 GHz | |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for a, side, span, s76, d76, s77, d77 in rcs_rows():
        lines.append(f"| {a:.2f} m | {side * 100:.1f} cm | {span * 100:.0f} cm | {s76:.0f} m² | {d76:.1f} dBsm "
                     f"| {s77:.0f} m² | {d77:.1f} dBsm |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(rcs_table_markdown(), end="")
