"""What the operating-system sandbox costs: a sandbox's start and each method process in it,
against process mode's fork server.

    python benchmarks/sandbox_overhead.py [--methods 20]

On one short outage run, ``raw-ins`` (the cheapest method: what is timed is the process, not
the method) runs ``--methods`` times in each mode, through ``evaluate`` as a suite runs it.
Prints, per mode, the first method's wall (the server's start and warm-up included), the median
of the rest, and the CPU they ran on.
"""

import argparse
import statistics
import time

import insbench as ib
from insbench.protocol import confine
from insbench.protocol.evaluate import evaluate
from insbench.store.provenance import cpu_model


def per_method_s(run, n):
    """Wall seconds of each of n method processes, one after another."""
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        evaluate(run, ["raw-ins"])
        out.append(time.perf_counter() - t0)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", type=int, default=20, help="method processes per mode")
    args = parser.parse_args()
    run = ib.build_run(ib.Scenario(protocol="outage", duration_s=900.0, outage_s=(10.0,)), 0)
    print(f"CPU: {cpu_model()}; raw-ins trains nothing: float64 mechanization only")
    for mode in ("process", "bwrap"):
        if mode == "bwrap" and (why := confine.unavailable()) is not None:
            print(f"bwrap: skipped ({why})")
            continue
        confine.use(mode)
        first, *rest = per_method_s(run, args.methods)
        print(
            f"{mode:8s} first method {first:6.2f} s (server start and warm-up), then "
            f"median {statistics.median(rest) * 1e3:6.1f} ms per method process "
            f"(min {min(rest) * 1e3:.1f}, max {max(rest) * 1e3:.1f})"
        )


if __name__ == "__main__":
    main()
