"""`radcal report RUN [--out FILE]`: the HTML report (plus CSV and JSON of its tables) of a run folder."""

from __future__ import annotations

from pathlib import Path

import typer

from radcal.commands.help import examples

EXAMPLES = examples(
    "radcal report runs/cal                        # runs/cal/report.html",
    "radcal report runs/quick -o quick.html --config rep --force",
)


def register(app: typer.Typer) -> None:
    @app.command("report", epilog=EXAMPLES)
    def report(
        run: Path = typer.Argument(..., metavar="RUN", help="Run folder (radcal run / calibrate / demo output) holding result.json files."),
        out: Path | None = typer.Option(None, "--out", "-o", metavar="FILE", help="HTML file to write (default RUN/report.html)."),
        config: str | None = typer.Option(None, "--config", metavar="NAME", help="Configuration the verdict speaks of (default: energy, else mlp+ray, mlp, rep+ray, rep)."),
        force: bool = typer.Option(False, "--force", help="Overwrite an existing report."),
        problem: Path | None = typer.Option(None, "--problem", metavar="DIR", help="Problem folder the results were computed on, when it moved (default: the one result.json records)."),
    ) -> None:
        """Write one self-contained HTML report of a calibration run, with report.csv and report.json beside it."""
        from radcal.cli import console

        paths = write_run_report(run, out, config=config, force=force, problem_dir=problem)
        console.print(f"report: {paths['html']}  (tables: {paths['csv'].name}, {paths['json'].name})")


def write_run_report(run: Path, out: Path | None = None, *, config: str | None = None,
                     force: bool = False, notes: list[str] | None = None, problem_dir: Path | None = None) -> dict[str, Path]:
    """Load the run, build the report and write it; an existing report is kept unless force."""
    from radcal.cli import err_console
    from radcal.errors import ConfigError
    from radcal.evaluate.report import build_report, write_report
    from radcal.evaluate.run_folder import check_report_output, load_run
    from radcal.io.outputs import check_output_file

    html_path = Path(out) if out is not None else Path(run) / "report.html"
    check_output_file(html_path, force, "report")
    inp = load_run(run, problem_dir=problem_dir)
    check_report_output(html_path, inp)
    if config is not None and config not in inp.results:
        raise ConfigError(f"--config {config}: no such configuration in this run (have: {', '.join(inp.results)})", run)
    inp.primary = config
    if notes:
        inp.notes = list(notes) + inp.notes
    with err_console.status("building the report"):
        report = build_report(inp)
    return write_report(report, html_path)
