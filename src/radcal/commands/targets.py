"""`radcal check-targets RUN [--json]`: the reflector-centre check of a run folder (issue 16; `radcal
targets` is the stage command that finds them).

Per scene and target: the plates' RMSE and inlier share, the spread of the centre across the stops
that saw it, the centre standard error its fit stated (and which fit), and every rejected candidate with the gate it failed (radcal.frontend.target_check).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from radcal.commands.help import examples

if TYPE_CHECKING:
    from radcal.frontend.target_check import TargetsCheck


EXAMPLES = examples(
    "radcal run data/quick --out runs/quick",
    "radcal check-targets runs/quick              # residual and centre spread per reflector",
    "radcal check-targets runs/quick --json",
)


def register(app: typer.Typer) -> None:
    @app.command("check-targets", epilog=EXAMPLES)
    def check_targets(
        run: Path = typer.Argument(..., metavar="RUN", help="Run folder whose targets stage is done (radcal run ... --to targets or further)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON document instead of the table."),
    ) -> None:
        """Check each fitted reflector: fit residual on the plates, the spread of its centre across stops, its stated centre error."""
        from radcal.cli import console
        from radcal.frontend.target_check import check_run_targets

        if as_json:
            print(json.dumps(check_run_targets(run).to_json(), indent=1))
            return
        with console.status("refitting each target per stop"):
            check = check_run_targets(run)
        for line in check_lines(check):
            console.print(line, highlight=False, markup=False, soft_wrap=True)


def check_lines(check: TargetsCheck) -> list[str]:
    lines = [f"targets of {check.run_dir}", f"  {'scene':<12} {'id':>3} {'centre (m)':<24} {'points':>7} {'stops':>5} "
             f"{'plate RMSE':>10} {'on plates':>9} {'spread':>9} {'sigma':>9}  fit"]  # fmt: skip
    for t in check.targets:
        c = ", ".join(f"{x:.3f}" for x in t.centre_scene)
        spread = "-" if t.centre_spread_mm != t.centre_spread_mm else f"{t.centre_spread_mm:.1f} mm"
        sigma = "-" if t.apex_sigma_m != t.apex_sigma_m else f"{1000 * t.apex_sigma_m:.1f} mm"  # the kept fit's stated centre error
        lines.append(f"  {t.scene:<12} {t.target_id:>3} ({c}){'':<{max(0, 22 - len(c))}} {t.num_points:>7} {len(t.stops):>5} "
                     f"{1000 * t.plate_rmse_m:>7.1f} mm {t.inlier_fraction:>9.0%} {spread:>9} {sigma:>9}  {t.fit or '-'}")  # fmt: skip
    if not check.targets:
        lines.append("  no fitted target")
    for r in check.rejected:
        lines.append(f"  rejected {r.scene} at ({', '.join(f'{x:.2f}' for x in r.centre_scene)}): gate {r.gate}: {r.reason}")
    lines += [f"  note: {n}" for n in check.notes]
    return lines
