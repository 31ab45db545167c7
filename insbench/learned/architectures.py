"""The seed paper's Table 2 as data: the three ConvNet depths' filters, pools and fully
connected widths, and the parameter count they give (no torch here, so reports and listings
read it cheaply)."""

from dataclasses import dataclass

from ..validation import require_choice, require_count
from .features import MAX_WINDOW

KERNEL = 3  # Table 2's "3x3", over time
POOL = 2  # Table 2's "2x2", over time


@dataclass(frozen=True)
class Architecture:
    """One column of Table 2: convolution filters grouped by the max-pool that closes each
    group, then the widths of the hidden fully connected layers."""

    conv_blocks: tuple
    fc: tuple

    @property
    def summary(self):
        """Table 2's layer counts, e.g. '2 conv + 2 pool + 1 FC' (hidden FC layers)."""
        n_conv = sum(len(block) for block in self.conv_blocks)
        return f"{n_conv} conv + {len(self.conv_blocks)} pool + {len(self.fc)} FC"

    @property
    def min_window(self):
        """Shortest window, epochs, that leaves one time step after every pool."""
        return POOL ** len(self.conv_blocks)

    def n_params(self, window, n_in, n_out):
        """Learned parameters of the network on windows of ``window`` epochs of ``n_in``
        channels with ``n_out`` outputs: each convolution's KERNEL x c_in x c_out weights and
        c_out biases, then each fully connected layer's, the first over the last filters times
        the time steps the pools leave (insbench.learned.network.build_network)."""
        total, channels, length = 0, n_in, window
        for block in self.conv_blocks:
            for filters in block:
                total += (KERNEL * channels + 1) * filters
                channels = filters
            length //= POOL
        width = channels * length
        for units in (*self.fc, n_out):
            total += (width + 1) * units
            width = units
        return total


ARCHITECTURES = {
    "shallow": Architecture(conv_blocks=((32,), (64,)), fc=(128,)),
    "medium": Architecture(conv_blocks=((32, 64), (128, 256)), fc=(512, 256)),
    "deep": Architecture(
        conv_blocks=((32, 64), (128, 256), (512, 512), (1024, 1024)), fc=(1024, 512, 256)
    ),
}


def architecture(depth, window):
    """The Architecture of a depth and the window checked against it: at least
    ``min_window`` (one time step after every pool) and at most MAX_WINDOW epochs."""
    arch = ARCHITECTURES[require_choice("depth", depth, tuple(ARCHITECTURES))]
    n_pools = len(arch.conv_blocks)
    window = require_count(
        "window",
        window,
        arch.min_window,
        f"convnet-{depth} halves it in {n_pools} max-pools",
        maximum=MAX_WINDOW,
    )
    return arch, window
