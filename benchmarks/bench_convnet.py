"""Training seconds per epoch and inference ms per window of the three Table 2 ConvNets.

One epoch is one pass of Adam steps (batch 64) over 1,500 windows (the training half of the
paper's 3000 s run at 1 Hz) at W = 64, through the same ``train_epoch`` the trainer runs.
Inference runs ``predict_network`` over the same windows. Each figure is the median of
``--repeats`` timings after a warm-up pass (oneDNN picks and caches its kernels on the
first call). Shared machines are noisy: compare medians, not single runs.

Usage::

    python benchmarks/bench_convnet.py [--threads 2] [--windows 1500] [--window 64] [--json]
"""

import argparse
import json
import statistics
import time

import numpy as np
import torch

from insbench.learned.architectures import ARCHITECTURES
from insbench.learned.network import (
    build_network,
    make_optimiser,
    predict_network,
    to_tensor,
    torch_threads,
    train_epoch,
)

# Measured on the project's 2-core machine with the first implementation (s per epoch).
REFERENCE_S_PER_EPOCH = {"shallow": 0.09, "medium": 0.47, "deep": 4.2}
REPEATS = {"shallow": 7, "medium": 5, "deep": 3}  # fewer for the slow net, same total time


def bench_depth(depth, n_windows, window, repeats, batch_size=64):
    """Median s per training epoch and ms per inference window of one depth."""
    gen = np.random.default_rng(0)
    x = gen.standard_normal((n_windows, window, 3))
    y = gen.standard_normal((n_windows, 3))
    xt, yt = to_tensor(x), to_tensor(y)
    torch.manual_seed(0)
    net = build_network(depth, window)
    optimiser = make_optimiser(net, 1e-3)
    epoch_s = []
    for i in range(repeats + 1):
        start = time.perf_counter()
        train_epoch(net, optimiser, xt, yt, gen.permutation(n_windows), batch_size)
        if i:  # the first pass is the warm-up
            epoch_s.append(time.perf_counter() - start)
    infer_ms = [predict_network(net, x)[1] for _ in range(repeats + 1)][1:]
    n_params = sum(p.numel() for p in net.parameters())
    return {
        "depth": depth,
        "n_params": n_params,
        "s_per_epoch": statistics.median(epoch_s),
        "infer_ms_per_window": statistics.median(infer_ms),
        "reference_s_per_epoch": REFERENCE_S_PER_EPOCH[depth],
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--windows", type=int, default=1500, help="windows per epoch")
    parser.add_argument("--window", type=int, default=64, help="epochs per window (W)")
    parser.add_argument("--repeats", type=int, default=None, help="timed passes per depth")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args(argv)
    with torch_threads(args.threads):
        rows = [
            bench_depth(d, args.windows, args.window, args.repeats or REPEATS[d])
            for d in ARCHITECTURES
        ]
    if args.json:
        print(json.dumps({"threads": args.threads, "windows": args.windows, "rows": rows}))
        return
    print(
        f"{args.windows} windows, W = {args.window}, {args.threads} threads, torch "
        f"{torch.__version__}"
    )
    print(f"{'depth':8} {'params':>11} {'s/epoch':>8} {'ref':>6} {'ms/window':>10}")
    for r in rows:
        print(
            f"{r['depth']:8} {r['n_params']:>11,} {r['s_per_epoch']:>8.3f} "
            f"{r['reference_s_per_epoch']:>6.2f} {r['infer_ms_per_window']:>10.4f}"
        )


if __name__ == "__main__":
    main()
