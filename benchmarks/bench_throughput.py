"""The optimiser's throughput: samples per second through the paper's MLP, forward and backward.

    .venv/bin/python benchmarks/bench_throughput.py [--runs 25] [--samples 8800] [--reps 20] [--threads 2]

Two ways of doing the same work, measured in one run and interleaved (A B A B ...) so that the
load of a shared machine falls on both alike; the ratio is of the medians of the per-repetition
times:

- batched: radcal.calib.model.BatchedMLP, the model the Monte Carlo optimises, R runs' networks
  in one baddbmm per layer (R = MonteCarloConfig.chunk_size by default);
- loop: a plain unbatched PyTorch loop of the same model, R torch.nn.Sequential(Linear, ReLU, ...)
  networks with the same weights, one forward and backward after another.

Inputs are the positional features (12 L values, L = CalibConfig.num_frequencies) of `--samples`
samples per run (default: half of a paper-size problem's samples after the 64-per-observation
cap, what a 50 % Monte Carlo run sees), the target an L1 loss against random energies. Also
measured: a single run (R = 1) both ways, the overhead of the batched form where nothing is
batched. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from _common import machine_info


def _loop_models(batched, torch):
    """R nn.Sequential copies of the batched networks (same weights)."""
    nn = torch.nn
    models = []
    layers = len(batched.weights)
    for b in range(batched.weights[0].shape[0]):
        mods = []
        for i in range(layers):
            W = batched.weights[i][b].detach()  # (in, out)
            lin = nn.Linear(W.shape[0], W.shape[1])
            with torch.no_grad():
                lin.weight.copy_(W.T)
                lin.bias.copy_(batched.biases[i][b, 0].detach())
            mods.append(lin)
            if i < layers - 1:
                mods.append(nn.ReLU())
        models.append(nn.Sequential(*mods))
    return models


def measure(runs: int, samples: int, reps: int, num_frequencies: int, hidden: int, layers: int, seed: int = 0) -> dict:
    import torch

    from radcal.calib.model import BatchedMLP, mlp_input_features

    f_in = mlp_input_features(num_frequencies)
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(runs, samples, f_in, generator=g) * 2 - 1
    y = torch.rand(runs, samples, generator=g)
    batched = BatchedMLP(f_in, hidden, layers, list(range(runs)))
    loop = _loop_models(batched, torch)
    with torch.no_grad():  # the two forms compute the same function
        diff = max(float((loop[b](x[b])[:, 0] - batched(x)[b]).abs().max()) for b in range(runs))

    def step_batched() -> None:
        batched.zero_grad(set_to_none=True)
        (batched(x) - y).abs().mean(-1).sum().backward()

    def step_loop() -> None:
        for b, m in enumerate(loop):
            m.zero_grad(set_to_none=True)
            (m(x[b])[:, 0] - y[b]).abs().mean().backward()

    for _ in range(2):  # warm-up: allocator, threads
        step_batched()
        step_loop()
    t_b, t_l = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        step_batched()
        t_b.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        step_loop()
        t_l.append(time.perf_counter() - t0)
    mb, ml = float(np.median(t_b)), float(np.median(t_l))
    n = runs * samples
    return {
        "runs": runs, "samples_per_run": samples, "reps": reps, "max_output_difference": diff,
        "batched_ms_per_step": round(1e3 * mb, 2), "loop_ms_per_step": round(1e3 * ml, 2),
        "batched_samples_per_s": round(n / mb), "loop_samples_per_s": round(n / ml),
        "ratio_batched_over_loop": round(ml / mb, 3),
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=None, help="networks per batch (default MonteCarloConfig.chunk_size)")
    ap.add_argument("--samples", type=int, default=8800, help="samples per run (paper problem, 50 %% subsample)")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    import torch

    from radcal.config import CalibConfig, MonteCarloConfig

    torch.set_num_threads(args.threads)
    cfg = CalibConfig()
    runs = args.runs or MonteCarloConfig().chunk_size
    common = dict(num_frequencies=cfg.num_frequencies, hidden=cfg.hidden_size, layers=cfg.num_layers)
    out = {
        "benchmark": "throughput",
        "machine": {**machine_info(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__},
        "model": {"input_features": 12 * cfg.num_frequencies, **common},
        "monte_carlo_chunk": measure(runs, args.samples, args.reps, **common),
        "single_run": measure(1, args.samples, args.reps, **common),
    }
    out["machine"]["load_avg_end"] = round(os.getloadavg()[0], 1)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
