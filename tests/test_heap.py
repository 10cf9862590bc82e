"""common/heap.py: what a process holds once set up is out of the collector's full passes."""

from __future__ import annotations

import gc
import weakref

from common import heap


def test_freeze_takes_the_live_heap_out_of_full_collections_and_collects_garbage_first():
    class Node:
        pass

    cycle = Node()
    cycle.me = cycle  # garbage only a full pass finds
    gone = weakref.ref(cycle)
    del cycle
    kept = [Node() for _ in range(1000)]
    try:
        heap.freeze()
        frozen = gc.get_freeze_count()
        assert frozen >= len(kept)
        tracked = {id(o) for o in gc.get_objects()}  # what a full pass walks
        assert not any(id(node) in tracked for node in kept)
        assert gone() is None  # the cycle was collected, not frozen
        heap.freeze(collect=False)  # later arrivals join, at no cost of a pass
        late = Node()
        assert any(o is late for o in gc.get_objects())
        heap.freeze(collect=False)
        assert not any(o is late for o in gc.get_objects())
    finally:
        gc.unfreeze()
