"""Why a target candidate was not fitted, and which refused candidates a scene's warnings name (issue 16).

Every gate of the targets stage (min_points in radcal.frontend.targets, the plate gates of
radcal.frontend.plate_fit.gate_failure, the declared model's of fit_choice._mesh_gate_failure) says
why it refuses a candidate as a GateFailure: the gate (its config field), the figure against its
limit, how far through the gates the candidate got, and the line the stage saves and prints.

Where a scene has fewer targets than expected, its warnings name as many refused candidates as
targets are missing, the likeliest targets first (likeliest_rejections), and count the rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

MORE_REJECTED_NOTE = " more candidates not fitted (refused at an earlier gate or by a wider margin: clutter, or a target seen too sparsely)"
"""How the stage's warnings count the rejected candidates they do not name (after the count)."""

OLD_MORE_REJECTED_NOTES = (" more candidates not fitted (fewer points: clutter, or a target seen too sparsely)",)
"""The count's wording in runs saved before session 31 (ranked by points then), still read back."""


class Stage(IntEnum):
    """How far a candidate got through the gates, in the order they run: a candidate refused at a
    later stage passed every earlier one."""

    POINTS = 0  # min_points
    RESIDUAL = 1  # max_fit_rmse_m (plates), max_mesh_rmse_m (the declared model)
    ON_PLATES = 2  # min_plate_inlier_fraction
    PLATES_SEEN = 3  # min_plate_points
    APEX = 4  # max_apex_sigma_m (either fit)


@dataclass(frozen=True)
class GateFailure:
    """A refused candidate's gate (the config field), its figure against the limit it failed, the
    stage it got to, and the stage's line (gate and figure, as saved in targets.json)."""

    gate: str
    figure: float
    limit: float
    stage: Stage
    message: str

    @property
    def shortfall(self) -> float:
        """How far from passing, as a ratio over 1: the figure over the limit for a `max_` gate,
        the limit over the figure for a `min_` gate (infinite for a figure of 0)."""
        over, under = (self.figure, self.limit) if self.gate.startswith("max_") else (self.limit, self.figure)
        return over / under if under > 0 else float("inf")


def likeliest_rejections(rejected: Sequence[tuple[int, GateFailure, str]], missing: int) -> list[str]:
    """The lines of the `missing` likeliest targets among the refused candidates (num_points, why,
    line), and how many more were refused.

    Ranked by the stage reached (later first), then by the shortfall (nearest to passing first),
    then by points. Why not points first: a sparsely seen target fits the reflector's shape and
    fails only the apex gate, while clutter with more points fails the RMSE gate; ranked by points,
    the warning named clutter 2.85 m up on dev `trihedral` and left the refused target in the count
    (BENCHMARKS.md, sessions 30-31).
    """
    ranked = sorted(rejected, key=lambda r: (-r[1].stage, r[1].shortfall, -r[0]))
    lines = [line for _, _, line in ranked[:missing]]
    if len(ranked) > missing:
        lines.append(f"{len(ranked) - missing}{MORE_REJECTED_NOTE}")
    return lines
