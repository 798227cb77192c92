"""Whether a kernel's short loop runs on one thread.

On the CPU a parallel loop costs its thread-pool dispatch (about 35 µs on 2
cores), which a loop over one body's nodes or triangles (a few thousand cheap
iterations) does not earn back: those run serially
(:data:`runtime.SERIAL_SHORT_LOOPS`). A batch of hypotheses makes the same loop
B times longer, and then both cores pay. The kernels take the choice as a
template argument (compiled once per choice).
"""

from . import runtime

#: Loops of more iterations than this run in parallel even on the CPU (the
#: default body: 6,154 nodes, 12,240 front-and-back triangles, one hypothesis).
SHORT = 20_000


def serial(iterations: int) -> bool:
    """Whether a loop of ``iterations`` cheap iterations runs on one thread."""
    runtime.ensure()
    return bool(runtime.SERIAL_SHORT_LOOPS and iterations <= SHORT)
