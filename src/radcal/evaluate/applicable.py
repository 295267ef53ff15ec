"""Which of the report's figures apply to a run, and why not where one does not (issue 19).

A figure whose data the run does not have says so in its place (and in report.json's
"figures") instead of drawing something misleading: the learnt elevation pattern of an `energy`
fit that fell back to reprojection is the clearest case.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from radcal.evaluate.report import ReportInput


def mlp_with(inp: ReportInput, primary: str, key: str) -> str | None:
    """The configuration whose extras carry `key` (an MLP's regression data): the primary, else mlp+ray, mlp."""
    return next((n for n in (primary, "mlp+ray", "mlp", *list(inp.results))
                 if n in inp.results and inp.results[n].extras.get(key)), None)


def learnt_pattern(inp: ReportInput, primary: str) -> tuple[str | None, str | None]:
    """(configuration whose learnt elevation pattern to draw, None) or (None, why there is none to draw).

    A fit that fell back to reprojection learnt no pattern: the beam parameters it carries are its
    start values or a rejected fit, and drawing them would look like a result."""
    names = [n for n in (primary, "energy", *list(inp.results)) if n in inp.results]
    energy = [n for n in dict.fromkeys(names) if inp.results[n].loss == "energy"
              or {"energy", "elevation_pattern"} & set(inp.results[n].extras)]
    if not energy:
        return None, "not available for this run\n(no energy configuration in it)"
    for n in energy:
        info = inp.results[n].extras.get("energy") or {}
        if info.get("used_energy", True) and inp.results[n].extras.get("elevation_pattern"):
            return n, None
    info = inp.results[energy[0]].extras.get("energy") or {}
    if info.get("used_energy", True) is False:
        reason = info.get("fallback_reason") or "no reason recorded"
        return None, f"{energy[0]} fell back to reprojection ({reason});\nno elevation pattern was learnt"
    return None, f"not available for this run\n({energy[0]}'s result carries no elevation pattern)"


def figure_status(inp: ReportInput, primary: str) -> dict[str, str]:
    """Per figure, "drawn" or the reason its place says it is not (report.json's "figures")."""
    no_problem = "no problem (observations) in this run: pass --problem DIR"
    status = {k: "drawn" for k in ("fig-6", "fig-7", "fig-8", "fig-9", "fig-10", "elevation-pattern",
                                   "loss-curves", "overlay")}
    if inp.problem is None:
        status.update({"fig-6": no_problem, "fig-7": no_problem, "overlay": no_problem})
    if not any(r.monte_carlo is not None and len(r.monte_carlo) for r in inp.results.values()):
        status["fig-8"] = "no Monte Carlo runs in this run (radcal calibrate --monte-carlo K)"
    if mlp_with(inp, primary, "regression_examples") is None:
        status["fig-9"] = "no MLP configuration (mlp, mlp+ray) in this run"
    if mlp_with(inp, primary, "regression_error") is None:
        status["fig-10"] = "no MLP configuration (mlp, mlp+ray) in this run"
    _, why_not = learnt_pattern(inp, primary)
    if why_not is not None:
        status["elevation-pattern"] = why_not.replace("\n", " ")
    if not any(len(np.asarray(v)) for r in inp.results.values() for v in r.loss_curves.values()):
        status["loss-curves"] = "no loss curves in any result"
    return status
