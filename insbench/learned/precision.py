"""Training precision: a method setting, resolved by the hardware it runs on.

``"float32"`` trains in float32 throughout; ``"bfloat16"`` runs the forward passes under CPU
autocast in bfloat16 (float32 master weights, optimiser state and loss); ``"auto"`` (every
method's default) is bfloat16 only where the CPU computes bfloat16 natively and where the
method's paired comparison showed its results unchanged by it, float32 everywhere else.

Native means oneDNN's bfloat16 units, AMX or AVX512-BF16: without them oneDNN emulates
bfloat16 and a training step is 15-30x slower than in float32 (AMD EPYC, AVX2: medium net
0.30 s against 4.72 s an epoch), where on an AMX machine it is 2.4-2.8x faster. The units alone
are not trusted: one layer's training step (``layer_step_s``, well under a second) must also be
faster in bfloat16.

The precision a result was trained in is part of its key, its record and its model's key, so
results of two precisions are never pooled (insbench.harness.config resolves it once per suite).
"""

import functools
import time
import warnings

from ..validation import require_choice

PRECISIONS = ("auto", "float32", "bfloat16")
TRAINED = ("float32", "bfloat16")  # what "auto" resolves to
BF16_UNITS = ("amx_bf16", "avx512_bf16")


class EmulatedPrecisionWarning(UserWarning):
    """bfloat16 asked for on a CPU that only emulates it."""


def check_precision(precision):
    """A key of PRECISIONS (the parameter's value, unresolved)."""
    return require_choice("precision", precision, PRECISIONS)


@functools.cache
def cpu_capability():
    """torch's name of the CPU's vector capability ('AVX2', 'AVX512', ...)."""
    import torch

    return torch.backends.cpu.get_cpu_capability()


@functools.cache
def bf16_units():
    """The CPU's native bfloat16 units torch detects, a subset of BF16_UNITS. Where Linux's
    /proc/cpuinfo lists none of their flags the answer is none without importing torch (a
    second or more), so a suite on such a CPU plans without it."""
    flags = _cpuinfo_flags()
    if flags is not None and not flags & set(BF16_UNITS):
        return ()
    import torch

    caps = getattr(torch.cpu, "get_capabilities", None)  # torch >= 2.10
    if caps is not None:
        found = caps()
        return tuple(u for u in BF16_UNITS if found.get(u))
    checks = {"amx_bf16": "_is_amx_tile_supported", "avx512_bf16": "_is_avx512_bf16_supported"}
    return tuple(u for u, fn in checks.items() if getattr(torch.cpu, fn, lambda: False)())


def _cpuinfo_flags():
    """The first CPU's flags in /proc/cpuinfo, or None where there is no such file."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return None


@functools.cache
def native_bf16():
    """True where bfloat16 training is native here: the units exist and a probe step in
    bfloat16 is faster than in float32 (under 0.3 s on such a CPU; none without the units)."""
    return bool(bf16_units()) and layer_step_s("bfloat16") < layer_step_s("float32")


@functools.cache
def layer_step_s(precision, rows=1024, width=384, repeats=5):
    """Median wall seconds of one layer's training step on one thread: the product of a batch
    (rows, width) with a (width, width) weight under autocast in ``precision``, and its
    backward pass; the medium net's largest products are of this size."""
    import torch

    gen = torch.Generator().manual_seed(0)
    x = torch.randn(rows, width, generator=gen)
    w = torch.randn(width, width, generator=gen, requires_grad=True)
    times = []
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(repeats + 1):
            start = time.perf_counter()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bfloat16"):
                out = x @ w
            out.float().sum().backward()
            times.append(time.perf_counter() - start)
    finally:
        torch.set_num_threads(before)
    return sorted(times[1:])[repeats // 2]


def resolve_precision(precision, bf16_eligible):
    """The precision a method trains in.

    Parameters
    ----------
    precision : {"auto", "float32", "bfloat16"}
        The method's setting.
    bf16_eligible : bool
        Whether the method's results were shown unchanged by bfloat16 (its paired comparison)
        and faster in it: only then does "auto" pick it.

    Returns
    -------
    {"float32", "bfloat16"}
    """
    check_precision(precision)
    if precision == "auto":
        return "bfloat16" if bf16_eligible and native_bf16() else "float32"
    if precision == "bfloat16" and not native_bf16():
        _warn_emulated()
    return precision


@functools.cache
def _warn_emulated():
    """Once per process: what an asked-for bfloat16 costs on this CPU."""
    slowdown = layer_step_s("bfloat16") / layer_step_s("float32")
    warnings.warn(
        f"precision = 'bfloat16' on a CPU without native bfloat16 ({cpu_capability()}, no "
        f"{' or '.join(BF16_UNITS)}): a layer's training step measured {slowdown:.1f}x slower "
        "than in float32; going on",
        EmulatedPrecisionWarning,
        stacklevel=3,
    )


def precision_report():
    """What decides "auto" on this machine: torch's CPU capability, the native bfloat16 units,
    whether bfloat16 is native (units and probe), and what "auto" resolves to for a method
    eligible for bfloat16."""
    return {
        "cpu_capability": cpu_capability(),
        "bf16_units": list(bf16_units()),
        "native_bf16": native_bf16(),
        "auto": resolve_precision("auto", bf16_eligible=True),
    }
