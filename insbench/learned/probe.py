"""What a training step costs on this machine, measured in well under a second.

The probe is one Adam step of the Table 2 medium net on a batch of paper-protocol windows, the
step the trainer repeats (insbench.learned.network.train_epoch), timed after a warm-up step. It
serves two purposes: to confirm that bfloat16 is faster where the CPU claims native units
(insbench.learned.precision), and to scale the cost table measured on another machine to this
one (insbench.harness.cost). The medium net stands for the three depths: its products are large
enough to run at the CPU's matrix rate, as the deep net's do, and small enough to time fast.
"""

import functools
import time

import numpy as np

PROBE_DEPTH, PROBE_WINDOW, PROBE_BATCH = "medium", 64, 16


@functools.cache
def training_step_s(precision, steps=5):
    """Wall seconds of one training step (forward in ``precision``, backward, Adam) of the
    probe net on one thread: the least of ``steps`` after a warm-up step, the step least
    disturbed by the rest of the machine (the rate is cached per machine and scales every
    estimate made there, so it must not keep one moment's load); cached for the process."""
    import torch

    from .network import build_network, make_optimiser, to_tensor, torch_threads, train_epoch

    gen = np.random.default_rng(0)
    x = to_tensor(gen.standard_normal((PROBE_BATCH, PROBE_WINDOW, 3)))
    y = to_tensor(gen.standard_normal((PROBE_BATCH, 3)))
    order, times = np.arange(PROBE_BATCH), []
    with torch_threads(1), torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        net = build_network(PROBE_DEPTH, PROBE_WINDOW)
        optimiser = make_optimiser(net, 1e-3)
        for _ in range(steps + 1):
            start = time.perf_counter()
            train_epoch(net, optimiser, x, y, order, PROBE_BATCH, precision=precision)
            times.append(time.perf_counter() - start)
    return min(times[1:])
