"""quad_fntsmc.heap.FrozenHeap: what the run's set-up built is out of the full collections
while it runs, and back in them after."""

import gc

import pytest

from quad_fntsmc.heap import FrozenHeap


@pytest.fixture(autouse=True)
def _only_explicit_collections():
    """Automatic collections off, so each full collection is one the test makes (an automatic
    one could do the refreeze early)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class _Node:
    """A container the collector tracks."""

    def __init__(self):
        self.peer = None


def _cycle():
    a, b = _Node(), _Node()
    a.peer, b.peer = b, a
    return a


def test_freeze_refreeze_count_and_unfreeze():
    assert gc.get_freeze_count() == 0
    setup = [_Node() for _ in range(1000)]
    with FrozenHeap() as heap:
        frozen = heap.freeze()
        assert frozen >= 1000 and gc.get_freeze_count() == frozen
        assert heap.figures()['full_collections'] == 0      # the freeze's own collect not counted
        later = [_Node() for _ in range(500)]    # built after the freeze: tracked, not frozen
        gc.collect()                             # the first full collection: frozen after it
        assert gc.get_freeze_count() >= frozen + 500
        refrozen = gc.get_freeze_count()
        gc.collect()                             # the second: nothing more frozen
        assert gc.get_freeze_count() == refrozen
        figures = heap.figures()
        assert figures['full_collections'] == 2 and figures['max_pause_ms'] > 0.0
        assert figures['frozen_objects'] == refrozen
    assert gc.get_freeze_count() == 0 and heap._on_gc not in gc.callbacks
    del setup, later


def test_a_cycle_dropped_while_frozen_is_collected_after_the_exit():
    import weakref
    obj = _cycle()
    ref = weakref.ref(obj)
    with FrozenHeap() as heap:
        heap.freeze()
        del obj
        gc.collect()
        assert ref() is not None                 # frozen: the collector does not see it
    gc.collect()
    assert ref() is None


def test_exit_without_freeze_changes_nothing():
    with FrozenHeap() as heap:
        pass
    assert gc.get_freeze_count() == 0 and heap.figures() == {
        'full_collections': 0, 'max_pause_ms': 0.0, 'frozen_objects': 0}
