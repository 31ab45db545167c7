"""Where the ConvNet trainer's time goes, and how close it runs to the CPU's peak.

For each Table 2 depth, one training epoch (Adam, batch 64, 1,500 windows of W = 64 by 3:
the paper protocol's training half, through the trainer's own network, optimiser and loss)
is timed phase by phase: data handling (the minibatch gather), forward, backward, the
optimiser step, and the validation pass (300 windows, inference batches), in float32 and
in bf16 autocast (insbench.learned.precision). The achieved GFLOP/s counts the
multiply-adds of the convolutions and fully connected layers (x2 flops, backward x2 the
forward) and is set against the machine's measured peaks: a large square matrix product in
float32 and in bfloat16 on the same threads.

``--quick`` profiles float32 only where the CPU has no native bfloat16 (emulated, a bf16 epoch
of the deep net takes minutes, and its 2048^3 peak product as long): the float32 path is what
such a machine runs. The CPU and its capability head the output.

Usage::

    python benchmarks/profile_trainer.py [--threads 1] [--windows 1500] [--quick] [--json]
"""

import argparse
import json
import statistics
import time

import numpy as np
import torch

from insbench.learned.architectures import ARCHITECTURES
from insbench.learned.network import (
    INFERENCE_BATCH,
    TimeConv,
    autocast,
    build_network,
    make_optimiser,
    to_tensor,
    torch_threads,
)
from insbench.learned.precision import TRAINED, cpu_capability, native_bf16
from insbench.store.provenance import cpu_model

DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}

PEAK_N = 2048  # size of the square matrix product that measures a peak


def forward_flops(net, window):
    """Flops of one window's forward pass: 2 per multiply-add of every TimeConv (at its
    layer's time length) and Linear."""
    flops, length = 0, window
    for layer in net:
        if isinstance(layer, TimeConv):
            flops += 2 * length * layer.in_features * layer.out_features
        elif isinstance(layer, torch.nn.Linear):
            flops += 2 * layer.in_features * layer.out_features
        elif type(layer).__name__ == "TimePool":
            length //= 2
    return flops


def peak_gflops(dtype, repeats=5):
    """Measured GFLOP/s of a PEAK_N square matrix product in dtype."""
    a = torch.randn(PEAK_N, PEAK_N).to(dtype)
    b = torch.randn(PEAK_N, PEAK_N).to(dtype)
    a @ b
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return 2 * PEAK_N**3 / min(times) / 1e9


def _now():
    return time.perf_counter()


def profile_epoch(depth, n_windows, window, precision, batch_size=64, repeats=2, compiled=False):
    """Seconds per phase of one epoch (median over repeats after a warm-up); ``compiled``
    runs the network through torch.compile (its compilation falls in the warm-up)."""
    gen = np.random.default_rng(0)
    x = to_tensor(gen.standard_normal((n_windows, window, 3)))
    y = to_tensor(gen.standard_normal((n_windows, 3)))
    n_val = n_windows // 5
    torch.manual_seed(0)
    net = build_network(depth, window)
    optimiser = make_optimiser(net, 1e-3)
    model = torch.compile(net) if compiled else net
    phases = {k: [] for k in ("data", "forward", "backward", "optimiser", "validation")}
    for rep in range(repeats + 1):
        spent = dict.fromkeys(phases, 0.0)
        net.train()
        for batch in torch.from_numpy(gen.permutation(n_windows)).split(batch_size):
            t0 = _now()
            xb, yb = x[batch], y[batch]
            t1 = _now()
            optimiser.zero_grad(set_to_none=True)
            with autocast(precision):
                out = model(xb)
            loss = torch.nn.functional.mse_loss(out.float(), yb)
            t2 = _now()
            loss.backward()
            t3 = _now()
            optimiser.step()
            loss.item()
            t4 = _now()
            for key, dt in zip(phases, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=False):
                spent[key] += dt
        net.eval()
        t5 = _now()
        with torch.inference_mode():
            for chunk in x[:n_val].split(INFERENCE_BATCH):
                with autocast(precision):
                    model(chunk)
        spent["validation"] = _now() - t5
        if rep:  # the first pass is the warm-up (oneDNN picks its kernels)
            for key in phases:
                phases[key].append(spent[key])
    seconds = {k: statistics.median(v) for k, v in phases.items()}
    train_flops = 3 * forward_flops(net, window) * n_windows  # forward + backward (2x)
    step_s = seconds["forward"] + seconds["backward"]
    return {
        "depth": depth,
        "precision": precision + (" compiled" if compiled else ""),
        "epoch_s": sum(seconds.values()),
        **{f"{k}_s": v for k, v in seconds.items()},
        "gflops_forward_backward": train_flops / step_s / 1e9,
        "mflop_per_window_forward": forward_flops(net, window) / 1e6,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--windows", type=int, default=1500, help="training windows")
    parser.add_argument("--window", type=int, default=64, help="epochs per window (W)")
    parser.add_argument("--depths", default=",".join(ARCHITECTURES), help="comma list")
    parser.add_argument("--batch", type=int, default=64, help="windows per Adam step")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    parser.add_argument(
        "--quick", action="store_true", help="float32 only on a CPU without native bfloat16"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args(argv)
    precisions = ("float32",) if args.quick and not native_bf16() else TRAINED
    variants = [(p, False) for p in precisions] + [(p, True) for p in precisions if args.compile]
    cpu = f"{cpu_model()} ({cpu_capability()}, native bfloat16: {native_bf16()})"
    with torch_threads(args.threads):
        peaks = {p: peak_gflops(DTYPES[p]) for p in precisions}
        rows = [
            profile_epoch(depth, args.windows, args.window, p, args.batch, compiled=c)
            for depth in args.depths.split(",")
            for p, c in variants
        ]
    if args.json:
        print(json.dumps({"cpu": cpu, "threads": args.threads, "peak_gflops": peaks, "rows": rows}))
        return
    print(
        f"{cpu}: {args.threads} thread(s), {args.windows} windows, W = {args.window}, "
        f"batch {args.batch}; "
        f"measured peak (matmul {PEAK_N}): "
        + ", ".join(f"{p} {g:.0f} GFLOP/s" for p, g in peaks.items())
    )
    head = (
        "depth",
        "precision",
        "epoch s",
        "data",
        "forward",
        "backward",
        "optim",
        "valid",
        "GFLOP/s",
        "% peak",
    )
    print("{:<8} {:<18} {:>8} {:>6} {:>8} {:>8} {:>6} {:>6} {:>8} {:>7}".format(*head))
    for r in rows:
        print(
            f"{r['depth']:<8} {r['precision']:<18} {r['epoch_s']:>8.3f} {r['data_s']:>6.3f} "
            f"{r['forward_s']:>8.3f} {r['backward_s']:>8.3f} {r['optimiser_s']:>6.3f} "
            f"{r['validation_s']:>6.3f} {r['gflops_forward_backward']:>8.1f} "
            f"{100 * r['gflops_forward_backward'] / peaks[r['precision'].split()[0]]:>6.1f}%"
        )


if __name__ == "__main__":
    main()
