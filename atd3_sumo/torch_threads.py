"""Run small torch networks on one intra-op thread.

The networks here are small (hidden 100, batches of a few hundred): extra intra-op threads
only add hand-off cost, and on a busy 2-core machine two threads fighting for the cores
made a TD3 update ~20x slower (7.6 ms vs 175 ms) and a SUMO policy pass ~50x slower.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def one_torch_thread() -> Iterator[None]:
    """Within the block torch uses one thread; the previous setting is restored after."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
