"""Run radcal's cross-cutting benchmarks, print their tables, and rewrite their BENCHMARKS.md sections.

    .venv/bin/python benchmarks/run_all.py [--quick] [--only accuracy,stages,...] [--write BENCHMARKS.md]
        [--json-dir DIR] [--jobs N]

Each benchmark is one command printing one JSON object (benchmarks/bench_<name>.py); this
harness runs them one after another, renders each as a Markdown table with the exact command,
the machine (`nproc`, lscpu's model name, load average) and the date, prints the tables, and with
--write replaces only its own sections of the file (between `<!-- run_all:NAME begin -->` and
`<!-- run_all:NAME end -->`; a missing section is appended), so the other engineers' sections
stay as they are. `--quick` runs the same scripts on the `quick` preset with few seeds and
iterations (`make bench-quick`, and tests/benchmarks/test_bench_quick.py): it checks that the
scripts run, its figures mean nothing. Exit status 1 when a benchmark failed.

The `stages` and `registration` benchmarks share one simulated dataset (raw files), simulated
by the first of them into a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
AXES = ("roll_deg", "pitch_deg", "yaw_deg", "x_cm", "y_cm", "z_cm")
AXIS_HEAD = ("roll (deg)", "pitch (deg)", "yaw (deg)", "x (cm)", "y (cm)", "z (cm)")


@dataclass(frozen=True)
class Bench:
    name: str
    title: str
    script: str
    full: tuple[str, ...]
    quick: tuple[str, ...]
    render: Callable[[dict], str]
    uses_dataset: bool = False


# --- rendering -----------------------------------------------------------------------------------
def _table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _f(v, digits: int = 3) -> str:
    """A number for a table: `digits` decimals, trailing zeros dropped; small ones in 2 significant digits."""
    if v is None:
        return "-"
    if not isinstance(v, float):
        return str(v)
    if v != v:
        return "nan"
    if v != 0 and abs(v) < 10 ** -(digits - 1):
        return f"{v:.2g}"
    text = f"{v:.{digits}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def render_accuracy(r: dict) -> str:
    out = [f"Source: {r['source']}, preset `{r['preset']}`, {r['seeds']} seeds per variant. "
           "Cells: median / worst absolute error over the seeds. Methods that failed on a seed are counted "
           "on the seeds where they ran (n)."]  # fmt: skip
    all_methods = ("initial", "rep", "mlp", "mlp+ray", "rep+ray", "energy", "baseline-2d", "baseline-persic")
    missing = [m for m in all_methods if m not in r["methods"]]
    if missing:
        out.append(f"Not run here: {', '.join(f'`{m}`' for m in missing)} (see the command).")
    lim = [m for m in ("mlp", "mlp+ray") if m in r["methods"]]
    if lim and set(r.get("mlp_variants", r["summary"])) < set(r["summary"]):
        out.append(f"{' and '.join(f'`{m}`' for m in lim)} ran on {', '.join(r.get('mlp_variants')) or 'no variant'} only.")
    for variant, v in r["summary"].items():
        out.append(f"\n**{variant}**: {v['description']} (median {v['observations_median']:.0f} observations)\n")
        rows = []
        for name, m in v["methods"].items():
            cells = [f"{_f(m['median'][a])} / {_f(m['worst'][a])}" for a in AXES]
            cov = m.get("coverage")
            rows.append([f"`{name}`", *cells, m["n"], f"{cov['fraction']:.2f}" if cov else "-", _f(m["time_s_median"], 1)])
        out.append(_table(["method", *AXIS_HEAD, "n", "95% cover", "time (s)"], rows))
    # coverage over every variant
    cov: dict[str, list[int]] = {}
    for v in r["summary"].values():
        for name, m in v["methods"].items():
            if "coverage" in m:
                c = cov.setdefault(name, [0, 0])
                c[0] += m["coverage"]["covered"]
                c[1] += m["coverage"]["of"]
    if cov:
        out.append("\n**Coverage of the reported 95 % intervals** (result.uncertainty; over seeds, axes and the "
                   "variants above; 0.95 is right, lower means overconfident):\n")  # fmt: skip
        variants = list(r["summary"])
        rows = []
        for name, (c, n) in cov.items():
            per = [f"{r['summary'][v]['methods'][name]['coverage']['fraction']:.2f}"
                   if "coverage" in r["summary"][v]["methods"].get(name, {}) else "-" for v in variants]  # fmt: skip
            rows.append([f"`{name}`", *per, f"**{c / n:.2f}** ({c}/{n})"])
        out.append(_table(["method", *variants, "all"], rows))
    for variant, v in r["summary"].items():
        crb = v.get("crb")
        if not crb:
            continue
        out.append(f"\n**Cramer-Rao bound** ({variant}): bound std at the truth (radcal.calib.crb; lidar target "
                   "centres, amplitudes, RCS and the learnt beam as nuisance parameters, noise levels from the energy fit), "
                   "then each method's RMSE over the seeds divided by it (1 = as good as any unbiased method can be):\n")  # fmt: skip
        if crb.get("not_available"):
            out.append(f"not available: {crb['not_available']}")
        for model in ("energy", "rep"):
            if model not in crb:
                continue
            label = "reprojection + peak energy" if model == "energy" else "reprojection only"
            rows = [[f"bound ({label})", *[_f(crb[model]["bound"][a], 3) for a in AXES]]]
            rows += [[f"`{n}` RMSE / bound", *[_f(x[a], 2) for a in AXES]] for n, x in crb[model]["rmse_over_bound"].items()]
            out.append(f"\n*{model} measurement model*\n")
            out.append(_table(["", *AXIS_HEAD], rows))
        if crb.get("energy_not_available"):
            out.append(f"\nenergy-model bound not available: {crb['energy_not_available']}")
    aims = r.get("aims", {})
    if "issue4_paper_median" in aims:
        a = aims["issue4_paper_median"]
        out.append(f"\nIssue 4 aim (paper, median: roll/pitch 0.3 deg, yaw 0.05 deg, x/y 1 cm, z 2 cm) met by: "
                   f"{', '.join(f'`{n}`' for n in a['met_by']) or 'none'}.")  # fmt: skip
    if "issue11_energy_median" in aims:
        per = aims["issue11_energy_median"]["per_variant"]
        out.append("Issue 11 aim for `energy` (median roll/pitch 0.1 deg, yaw 0.02 deg, x/y 0.3 cm, z 0.5 cm; no axis worse "
                   "than `rep` on any seed): " + "; ".join(
                       f"{v}: medians {'met' if e['met'] else 'not met'}, no seed worse "
                       + ("met" if e["axes_worse_than_rep"] == 0 else f"not met ({e['axes_worse_than_rep']} seed-axes worse than rep)")
                       for v, e in per.items()) + ".")  # fmt: skip
    m = r["machine"]
    out.append(f"\n{r['wall_s']:.0f} s wall in {m['jobs']} processes of 1 torch thread each.")
    return "\n".join(out)


def render_stages(r: dict) -> str:
    rows = []
    sim = r.get("simulate", {})
    if "wall_s" in sim:
        rows.append(["simulate dataset (not a stage)", _f(sim["wall_s"], 1), _f(sim.get("cpu_s"), 1), _f(sim.get("rss_start_mb"), 0), _f(sim.get("peak_rss_mb"), 0), ""])  # noqa: E501
    for stage, s in r.get("stages", {}).items():
        note = s.get("error", "")
        summ = s.get("summary", {})
        if stage == "radar" and "observations" in summ:
            note = f"{summ['observations']} observations, {summ['samples']} samples"
        if stage == "calibrate" and "loss" in summ:
            note = f"default configuration `{summ['loss']}`"
        rows.append([f"{stage}", _f(s.get("wall_s"), 1), _f(s.get("cpu_s"), 1), _f(s.get("rss_start_mb"), 0), _f(s.get("peak_rss_mb"), 0), note])
    for name, s in r.get("calibrate", {}).items():
        rows.append([f"calibrate `{name}`", _f(s.get("wall_s"), 1), _f(s.get("cpu_s"), 1), _f(s.get("rss_start_mb"), 0), _f(s.get("peak_rss_mb"), 0),
                     s.get("error", "" if s.get("converged", True) else "not converged")])  # fmt: skip
    for name, s in r.get("monte_carlo", {}).items():
        rows.append([f"Monte Carlo `{name}` runs", _f(s.get("wall_s"), 1), _f(s.get("cpu_s"), 1), _f(s.get("rss_start_mb"), 0), _f(s.get("peak_rss_mb"), 0),  # noqa: E501
                     s.get("error", f"{s.get('converged')} of {s.get('runs')} converged")])  # fmt: skip
    text = [f"Preset `{r['preset']}`, seed {r['seed']}: raw files at full lidar resolution through `radcal.pipeline`, "
            "each stage in a process of its own (RSS at start: imports and the loaded artefacts before it; peak: VmHWM).\n",
            _table(["stage", "wall (s)", "CPU (s)", "RSS at start (MB)", "peak RSS (MB)", "note"], rows)]  # fmt: skip
    if "frontend_total_s" in r:
        text.append(f"\nRaw files to problem (stops + map + targets + radar): **{r['frontend_total_s']} s** wall (issue 5: at most 180 s).")
    return "\n".join(text)


def render_registration(r: dict) -> str:
    rows = []
    for name, b in r.get("backends", {}).items():
        rows.append([f"`{name}`", _f(b["median_translation_cm"]), _f(b["worst_translation_cm"]), _f(b["median_rotation_deg"], 4),
                     _f(b["worst_rotation_deg"], 4), b["failures_over_5cm_or_1deg"], _f(b["median_time_s"]), _f(b["total_time_s"], 2)])  # fmt: skip
    text = [f"{r.get('pairs')} consecutive stop pairs of the simulated dataset, one prepared sweep per stop (prepare_sweep "
            f"median {r.get('prepare_sweep_median_s')} s, not counted); both ICPs start from the same FPFH+RANSAC pose.\n",
            _table(["back end", "median t (cm)", "worst t (cm)", "median R (deg)", "worst R (deg)", "failures (>5 cm or >1 deg)",
                    "median time (s)", "total (s)"], rows)]  # fmt: skip
    return "\n".join(text)


def render_uncertainty(r: dict) -> str:
    out = [f"Source: radcal.sim.simulate_problem, preset `{r['preset']}` with {r['stops_per_scene']} stops per scene, "
           f"{r['seeds']} seeds per variant. Tuned on: {', '.join(r['tuned'])}; held out: {', '.join(r['held_out'])}. "
           "Cells: share of 95 % intervals holding the truth (aim 0.90-0.98) / median |error| / sigma (aim 0.45-0.9); "
           "good: the share of parameters the verdict calls good whose error is within the stated limit (aim >= 0.9)."]
    for group, g in r["summary"].items():
        rows = []
        for m, ests in g["methods"].items():
            for e, s in ests.items():
                vg = s["verdict_good"]
                rows.append([m, e, s["n"], *[f"{_f(s['coverage95'][a], 2)} / {_f(s['median_error_over_sigma'][a], 2)}"
                                             for a in AXES],
                             f"{_f(vg['share'], 2)} ({vg['within_limit']}/{vg['said_good']})"])
        out.append(f"\n**{group.replace('_', '-')}** ({g['problems']} problems):\n")
        out.append(_table(["method", "estimator", "n", *AXIS_HEAD, "good"], rows))
    return "\n".join(out)


def render_throughput(r: dict) -> str:
    rows = []
    for key, label in (("monte_carlo_chunk", "Monte Carlo chunk"), ("single_run", "single run")):
        m = r[key]
        rows.append([label, m["runs"], m["samples_per_run"], f"{m['batched_samples_per_s']:,}", f"{m['loop_samples_per_s']:,}",
                     f"**{m['ratio_batched_over_loop']:.2f}**", f"{m['max_output_difference']:.1e}"])  # fmt: skip
    md = r["model"]
    return "\n".join([
        f"The paper's MLP ({md['layers']} layers, hidden {md['hidden']}, {md['input_features']} input features), forward and "
        f"backward of an L1 loss, {r['machine']['torch_threads']} torch threads; batched = radcal's BatchedMLP (baddbmm), "
        "loop = the same networks as plain torch.nn.Sequential one after another; medians of interleaved repetitions.\n",
        _table(["case", "networks", "samples each", "batched samples/s", "loop samples/s", "batched / loop", "max abs difference"], rows)])  # fmt: skip  # noqa: E501


BENCHES = (
    Bench("accuracy", "Accuracy on the paper preset, interval coverage, Cramer-Rao bound", "bench_accuracy.py",
          ("--seeds", "5", "--variants", "paper", "--crb-variants", "paper"),
          ("--preset", "quick", "--seeds", "1", "--variants", "paper,beam_3deg", "--methods",
           "initial,rep,mlp,mlp+ray,rep+ray,baseline-2d,baseline-persic", "--set", "iterations=40",
           "--set", "rep_warmup_iterations=20", "--set", "network_warmup_iterations=10"), render_accuracy),
    Bench("accuracy_variants", "Accuracy on harder variants of the paper preset", "bench_accuracy.py",
          # every method on every variant: the MLP configurations cost ~7 s a problem since the 8-sample defaults
          ("--seeds", "5", "--variants", "half_stops,radar_noise_x2,guess_5deg_30cm,flat_targets,beam_1deg,beam_3deg",
           "--crb-variants", ""),
          ("--preset", "quick", "--seeds", "1", "--variants", "half_stops", "--methods", "initial,rep,rep+ray,baseline-2d",
           "--crb-variants", "", "--set", "iterations=40"), render_accuracy),
    Bench("stages", "Speed and memory per stage", "bench_stages.py", ("--mc", "rep:100,mlp:100,energy:100"),
          ("--preset", "quick", "--configs", "rep,mlp", "--mc", "rep:8", "--set", "iterations=40",
           "--set", "rep_warmup_iterations=20", "--set", "network_warmup_iterations=10"), render_stages, uses_dataset=True),
    Bench("registration", "Registration back ends", "bench_registration.py", ("--pairs", "12"),
          ("--preset", "quick", "--pairs", "3"), render_registration, uses_dataset=True),
    Bench("uncertainty", "Does the stated uncertainty hold? Coverage, |error| / sigma, the verdict's good (issue 18)",
          "bench_uncertainty.py",
          ("--seeds", "6", "--methods", "rep,energy", "--plot", "docs/img/uncertainty_calibration.png"),
          ("--preset", "quick", "--seeds", "1", "--variants", "paper", "--methods", "rep"), render_uncertainty),
    Bench("throughput", "Optimiser throughput: batched vs plain loop", "bench_throughput.py", (),
          ("--reps", "2", "--samples", "1000", "--runs", "4", "--threads", "1"), render_throughput),
)  # fmt: skip


# --- running and writing -------------------------------------------------------------------------
def machine_line() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        cpu = next((ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name")), "?")
    except OSError:
        cpu = "?"
    nproc = subprocess.run(["nproc"], capture_output=True, text=True, check=False).stdout.strip() or str(os.cpu_count())
    return f"`nproc` {nproc}, {cpu}"


def run_bench(bench: Bench, quick: bool, extra: list[str], log_dir: Path | None, override: list[str] | None = None
              ) -> tuple[dict | None, str, float, str]:
    args = [*(override if override is not None else bench.quick if quick else bench.full), *extra]
    cmd = [sys.executable, str(HERE / bench.script), *args]
    shown = " ".join([".venv/bin/python", f"benchmarks/{bench.script}", *map(shlex.quote, args)])
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if log_dir is not None:
        (log_dir / f"{bench.name}.stderr.txt").write_text(p.stderr)
    if p.returncode != 0:
        tail = "\n".join(p.stderr.strip().splitlines()[-5:])
        return None, shown, wall, f"exit {p.returncode}: {tail}"
    try:
        return json.loads(p.stdout), shown, wall, ""
    except json.JSONDecodeError as exc:
        return None, shown, wall, f"output is not one JSON object: {exc}"


def section(bench: Bench, report: dict | None, command: str, wall: float, error: str, machine: str) -> str:
    load = ""
    if report and "machine" in report:
        m = report["machine"]
        if "load_avg_start" in m:
            load = f", load average {m['load_avg_start']} at the start"
            if "load_avg_end" in m:
                load += f", {m['load_avg_end']} at the end"
    date = report.get("machine", {}).get("date") if report else time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    body = render_safe(bench, report) if report is not None else f"**failed**: {error}"
    return "\n".join([
        f"<!-- run_all:{bench.name} begin (written by benchmarks/run_all.py; edits here are replaced) -->",
        f"### {bench.title} (`benchmarks/{bench.script}`)", "", "```console", f"$ {command}", "```", "",
        f"Machine: {machine}; {date}{load}; {wall:.0f} s for the command.", "", body, "",
        f"<!-- run_all:{bench.name} end -->"])  # fmt: skip


def render_safe(bench: Bench, report: dict) -> str:
    try:
        return bench.render(report)
    except Exception as exc:  # a renderer bug must not lose the figures: show the JSON's summary
        return f"(table could not be rendered: {type(exc).__name__}: {exc})\n\n```json\n{json.dumps(report.get('summary', report), indent=1)[:4000]}\n```"  # noqa: E501


def write_sections(path: Path, sections: dict[str, str]) -> None:
    import fcntl

    from radcal.io.atomic import write_text_atomic

    # two harnesses may finish at once: read-modify-write under a lock so neither loses the other's section
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        _write_sections_locked(path, sections, write_text_atomic)


def _write_sections_locked(path: Path, sections: dict[str, str], write_text_atomic) -> None:
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    for name, body in sections.items():
        pattern = re.compile(rf"<!-- run_all:{re.escape(name)} begin.*?<!-- run_all:{re.escape(name)} end -->", re.S)
        if pattern.search(text):
            text = pattern.sub(lambda _m: body, text, count=1)  # noqa: B023
        else:
            if "<!-- run_all:" not in text:
                text = text.rstrip("\n") + "\n\n## Cross-cutting benchmarks (`benchmarks/run_all.py`)\n\n" \
                       "`make bench` rewrites the sections between the run_all comments; the other sections are kept.\n"
            text = text.rstrip("\n") + "\n\n" + body + "\n"
    write_text_atomic(path, text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small and fast: checks that the scripts run")
    ap.add_argument("--only", default=None, help=f"comma-separated subset of {', '.join(b.name for b in BENCHES)}")
    ap.add_argument("--write", type=Path, default=None, help="rewrite this file's run_all sections (BENCHMARKS.md)")
    ap.add_argument("--json-dir", type=Path, default=None, help="also keep each benchmark's JSON and stderr here")
    ap.add_argument("--jobs", type=int, default=None, help="processes for the accuracy benchmark (default: nproc)")
    ap.add_argument("--args", dest="overrides", action="append", default=[], metavar="NAME=ARGS",
                    help="run benchmark NAME with these arguments instead of its defaults (shown in its section)")
    args = ap.parse_args()
    overrides = {}
    for item in args.overrides:
        name, _, rest = item.partition("=")
        overrides[name] = shlex.split(rest)
    chosen = list(BENCHES)
    if args.only:
        names = args.only.split(",")
        unknown = [n for n in names if n not in {b.name for b in BENCHES}]
        if unknown:
            ap.error(f"unknown benchmark(s): {', '.join(unknown)}")
        chosen = [b for b in BENCHES if b.name in names]
    if args.json_dir:
        args.json_dir.mkdir(parents=True, exist_ok=True)
    machine = machine_line()
    write_to = args.write
    if args.quick and write_to is not None and write_to.resolve() == (ROOT / "BENCHMARKS.md").resolve():
        print("[run_all] --quick figures mean nothing: BENCHMARKS.md is not rewritten with them", file=sys.stderr)
        write_to = None
    tmp = Path(tempfile.mkdtemp(prefix="radcal-run-all-"))
    sections: dict[str, str] = {}
    failed = []
    t_all = time.perf_counter()
    try:
        for bench in chosen:
            extra: list[str] = []
            if bench.uses_dataset and "--dataset" not in overrides.get(bench.name, []):
                extra += ["--dataset", str(tmp / "dataset")]
            if bench.name.startswith("accuracy") and args.jobs:
                extra += ["--jobs", str(args.jobs)]
            print(f"[run_all] {bench.name} ...", file=sys.stderr, flush=True)
            report, command, wall, error = run_bench(bench, args.quick, extra, args.json_dir, overrides.get(bench.name))
            # the shared dataset lives in a temporary folder: show the command without it
            command = command.replace(f" --dataset {tmp / 'dataset'}", "")
            if report is None:
                failed.append(bench.name)
                print(f"[run_all] {bench.name} FAILED after {wall:.0f} s: {error}", file=sys.stderr, flush=True)
            else:
                print(f"[run_all] {bench.name} done in {wall:.0f} s", file=sys.stderr, flush=True)
                if args.json_dir:
                    (args.json_dir / f"{bench.name}.json").write_text(json.dumps(report, indent=1) + "\n")
            sections[bench.name] = section(bench, report, command, wall, error, machine)
            print(sections[bench.name] + "\n", flush=True)
            if write_to is not None:  # section by section: a long run keeps what it has finished
                write_sections(write_to, {bench.name: sections[bench.name]})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    total = time.perf_counter() - t_all
    print(f"[run_all] {len(chosen)} benchmarks in {total:.0f} s ({'quick' if args.quick else 'full'}); "
          f"failed: {', '.join(failed) or 'none'}", file=sys.stderr)  # fmt: skip
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
