"""Speed and memory of every stage on the simulator's `paper` preset: wall time and peak RSS.

    .venv/bin/python benchmarks/bench_stages.py [--preset paper] [--dataset DIR] [--run DIR]
        [--configs rep,mlp,mlp+ray,rep+ray,energy] [--mc rep:100,mlp:25] [--set calib.KEY=VALUE]

Each stage runs in a process of its own, so that its peak RSS (VmHWM of that
process) is the stage's and not the largest of all before it: the pipeline stages (stops, map,
targets, radar, calibrate with the run's default configuration, evaluate = the HTML report)
through radcal.pipeline.run_pipeline(to_stage=...), which loads the earlier stages' artefacts
from the run folder and computes only the asked one; then, on the run's problem, calibrate
under each configuration, and the Monte Carlo (`--mc LOSS:RUNS,...`, 50 % subsamples). The
stage's wall time is measured around the stage alone (pipeline on_stage callbacks); `rss_start`
is the process's RSS when the stage starts (imports and loaded artefacts), `peak_rss` its peak.
The dataset (raw files at full lidar resolution) is simulated first unless --dataset names one;
its time is reported but is not a stage. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import cpu_s_with_workers, machine_info


def _status_mb(key: str) -> float | None:
    """A memory line of /proc/self/status (e.g. VmRSS, VmHWM) in MB; None where there is none."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(f"{key}:"):
                return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return None


def _rss_now_mb() -> float:
    mb = _status_mb("VmRSS")
    return float("nan") if mb is None else mb


def _peak_rss_mb() -> float:
    """This process's peak RSS: VmHWM (ru_maxrss would carry the parent's peak across exec)."""
    mb = _status_mb("VmHWM")
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1) if mb is None else mb


def _calib_config(sets: list[str], loss: str | None = None):
    import yaml

    from radcal.config import CalibConfig

    upd: dict = {}
    for item in sets:
        key, _, value = item.partition("=")
        upd[key.removeprefix("calib.")] = yaml.safe_load(value)
    if loss:
        upd["loss"] = loss
    return CalibConfig(**{**CalibConfig().model_dump(), **upd})


# --- what a child process runs -------------------------------------------------------------------
def child(job: dict) -> dict:
    """Run one stage and measure it (in a fresh process)."""
    kind = job["kind"]
    if kind == "simulate":
        from radcal.sim import simulate_dataset

        rss0, t0, c0 = _rss_now_mb(), time.perf_counter(), time.process_time()
        simulate_dataset(job["dataset"], job["preset"], job["seed"], force=True)
        return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "rss_start_mb": rss0}
    if kind == "pipeline":
        from radcal.config import RunConfig
        from radcal.pipeline import run_pipeline

        config = RunConfig(calib=_calib_config(job["sets"]))
        marks: dict = {}

        def on_stage(stage: str, what: str) -> None:
            if stage == job["stage"] and what == "start":
                marks.update(rss0=_rss_now_mb(), t0=time.perf_counter(), c0=time.process_time())
            elif stage == job["stage"] and what in ("done", "skipped"):
                marks.update(wall=time.perf_counter() - marks["t0"], cpu=time.process_time() - marks["c0"], what=what)

        res = run_pipeline(job["dataset"], job["run"], config, to_stage=job["stage"], on_stage=on_stage)
        if "wall" not in marks:
            return {"error": f"stage {job['stage']} did not run (ran {res.ran}, loaded {res.loaded})"}
        out = {"wall_s": marks["wall"], "cpu_s": marks["cpu"], "rss_start_mb": marks["rss0"]}
        if marks["what"] == "skipped":
            out["error"] = "skipped: the stage's module is not in this build"
        summary = res.summaries[job["stage"]].to_json() if job["stage"] in res.summaries else {}  # typed since issue 21
        out["summary"] = {k: v for k, v in summary.items() if k != "warnings"}
        out["warnings"] = len(summary.get("warnings", []))
        return out
    from radcal.io.problem import read_problem

    problem = read_problem(Path(job["run"]) / "problem")
    config = _calib_config(job["sets"], job["loss"])
    if kind == "calibrate":
        from radcal.calib import calibrate

        rss0, t0, c0 = _rss_now_mb(), time.perf_counter(), time.process_time()
        r = calibrate(problem, config)
        return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "rss_start_mb": rss0,
                "observations": problem.num_observations, "converged": bool(r.converged)}
    if kind == "monte_carlo":
        from radcal.calib import monte_carlo
        from radcal.config import MonteCarloConfig

        # energy's runs go over worker processes: theirs count too
        rss0, t0, c0 = _rss_now_mb(), time.perf_counter(), cpu_s_with_workers()
        m = monte_carlo(problem, config, MonteCarloConfig(runs=job["runs"]))
        return {"wall_s": time.perf_counter() - t0, "cpu_s": cpu_s_with_workers() - c0,
                "rss_start_mb": rss0, "runs": job["runs"], "converged": int(m.converged.sum())}
    raise ValueError(kind)


def _run_child(job: dict, timeout_s: float) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(job)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout_s:.0f} s"}
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode != 0 or not lines:
        tail = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"error": f"exit {p.returncode}: {tail[:300]}"}
    out = json.loads(lines[-1])
    for k in ("wall_s", "cpu_s"):
        if k in out:
            out[k] = round(out[k], 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dataset", type=Path, default=None, help="a simulated dataset (simulated here when missing)")
    ap.add_argument("--run", type=Path, default=None, help="run folder (default: a temporary one)")
    ap.add_argument("--configs", default=None, help="configurations to time on the run's problem (default: all)")
    ap.add_argument("--mc", default="rep:100", help="LOSS:RUNS,... Monte Carlo runs to time ('' for none)")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="calib.KEY=VALUE (YAML value)")
    ap.add_argument("--timeout-s", type=float, default=900.0, help="per stage")
    args = ap.parse_args()
    if args.child is not None:
        out = child(json.loads(args.child))
        out["peak_rss_mb"] = _peak_rss_mb()
        print(json.dumps(out))
        return

    from radcal.calib.solvers import SOLVERS as FURTHER_CONFIGS
    from radcal.pipeline import STAGES
    from radcal.types import LOSS_NAMES

    configs = args.configs.split(",") if args.configs else [*LOSS_NAMES, *FURTHER_CONFIGS]
    tmp = Path(tempfile.mkdtemp(prefix="radcal-bench-stages-"))
    report: dict = {"benchmark": "stages", "preset": args.preset, "seed": args.seed, "machine": machine_info(),
                    "calib_overrides": args.sets, "stages": {}}  # fmt: skip
    t_all = time.perf_counter()
    try:
        dataset = args.dataset or tmp / "dataset"
        run = args.run or tmp / "run"
        base = {"dataset": str(dataset), "run": str(run), "preset": args.preset, "seed": args.seed, "sets": args.sets}
        if not (dataset / "dataset.yaml").is_file():
            report["simulate"] = _run_child({**base, "kind": "simulate"}, args.timeout_s)
        else:
            report["simulate"] = {"note": f"dataset given: {dataset}"}
        if run.exists():
            shutil.rmtree(run)
        for stage in STAGES:
            r = _run_child({**base, "kind": "pipeline", "stage": stage}, args.timeout_s)
            report["stages"][stage] = r
            print(json.dumps({"stage": stage, **{k: v for k, v in r.items() if k != "summary"}}), file=sys.stderr, flush=True)
            if "error" in r and stage != "evaluate":
                break
        if (run / "problem").is_dir():
            report["calibrate"] = {}
            for name in configs:
                r = _run_child({**base, "kind": "calibrate", "loss": name}, args.timeout_s)
                report["calibrate"][name] = r
                print(json.dumps({"calibrate": name, **r}), file=sys.stderr, flush=True)
            report["monte_carlo"] = {}
            for item in [x for x in args.mc.split(",") if x]:
                name, _, runs = item.partition(":")
                r = _run_child({**base, "kind": "monte_carlo", "loss": name, "runs": int(runs or 100)}, args.timeout_s)
                report["monte_carlo"][f"{name} x{runs or 100}"] = r
                print(json.dumps({"monte_carlo": item, **r}), file=sys.stderr, flush=True)
        front = [report["stages"].get(s, {}).get("wall_s") for s in ("stops", "map", "targets", "radar")]
        if all(isinstance(v, (int, float)) for v in front):
            report["frontend_total_s"] = round(sum(front), 1)  # raw files -> problem (issue 5: <= 180 s)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    report["wall_s"] = round(time.perf_counter() - t_all, 1)
    report["machine"]["load_avg_end"] = round(os.getloadavg()[0], 1)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
