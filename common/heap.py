"""The set-up heap, taken out of the garbage collector's full passes.

A full (generation 2) collection walks every object a process holds. In a server or a fleet
that is over 100,000 objects (modules, compiled kernels, the map) and takes 25 ms on a quiet
machine, 50-90 ms on a busy one: a pause in the middle of a spawn storm or of a tick's
answers. What is alive once a process is set up lives as long as the process, so it is
frozen (``gc.freeze``): full passes no longer walk it, and what comes after is collected
as before.
"""

from __future__ import annotations

import gc


def freeze(collect: bool = True) -> None:
    """Freeze what is alive now; ``collect`` first (a full pass, once) so that no garbage
    is frozen with it. Cheap without ``collect``: for what a first call brought in."""
    if collect:
        gc.collect()
    gc.freeze()
