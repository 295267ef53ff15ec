"""Why a target candidate was not fitted, and which refused candidates a scene's warnings name (issue 16).

Every gate of the targets stage (min_points in radcal.frontend.targets, the plate gates of
radcal.frontend.plate_fit.gate_failure, the declared model's of fit_choice._mesh_gate_failure) says
why it refuses a candidate as a GateFailure: the gate (its config field), the figure against its
limit, how far through the gates the candidate got, and the line the stage saves and prints; a
refusal by the apex gate also says how many times its points would pass it (with_points_needed).

Where a scene has fewer targets than expected, its warnings name as many refused candidates as
targets are missing, the likeliest targets first (likeliest_rejections), and count the rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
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


MAD_REL_SE = 1.166
"""Relative standard error of a noise measured as 1.4826 x the median absolute deviation of n normal residuals,
times sqrt(n) (its asymptotic efficiency is 0.37 of the standard deviation's): the ray refit's range noise."""
PLATE_RMSE_REL_SE = 0.7071
"""The same for an RMS of n normal residuals, sqrt(1/2): the plate fit's plate RMSE."""


def with_points_needed(failure: GateFailure, num_residuals: int, rel_se: float) -> GateFailure:
    """A refusal by max_apex_sigma_m with how many times its points, seen from the same views, would bring
    its apex standard error under the limit: (figure / limit)^2, and that at the noise's estimate two
    standard errors up (the noise is measured on the fit's own num_residuals residuals; rel_se: MAD_REL_SE
    or PLATE_RMSE_REL_SE); any other refusal unchanged.

    Why that factor: either fit's apex error is the measured noise through the points' geometry, sigma^2
    (J^T J)^-1 for the ray refit, plate RMSE^2 sum 1/n_k for the plate fit; m times the points from the
    same views (m times the static sweeps of each stop: the targets stage fits all of them) scale J^T J and
    each n_k by m, so the error by 1/sqrt(m). Why the upper figure: on 50 rays the noise is known to 16 %
    and the factor to about a third (BENCHMARKS.md, session 32). Not where the rays meet too few faces to
    place the apex at all (figure over 1 m): more of the same views do not.
    """
    if failure.gate != "max_apex_sigma_m" or not failure.figure < 1.0:
        return failure
    factor = (failure.figure / failure.limit) ** 2
    upper = factor * (1.0 + 2.0 * rel_se / math.sqrt(max(num_residuals, 1))) ** 2
    note = f"; {factor:.1f}x its points from the same views would bring it under the limit, {upper:.1f}x at two standard errors of its noise"
    return replace(failure, message=f"{failure.message}{note} (more static sweeps per stop)")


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
