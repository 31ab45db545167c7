"""The seed tree. Every random draw of a run comes from one named stream of its root seed, so a
run is reproducible bit for bit and the streams are independent of each other."""

import numpy as np

STREAMS = ("trajectory", "imu_errors", "imu_noise", "gnss", "model_init")


def rng(seed, stream):
    """numpy Generator for one named stream of the root seed (root -> STREAMS, in that order)."""
    if stream not in STREAMS:
        raise ValueError(f"stream = {stream!r}: allowed values are {', '.join(STREAMS)}")
    children = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
    return np.random.default_rng(children[STREAMS.index(stream)])
