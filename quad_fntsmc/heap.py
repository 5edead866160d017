"""Keep a run's set-up out of the garbage collector's full collections while the run goes on.

A full (generation-2) collection walks every container object the process holds. With numba,
llvmlite, scipy, rclpy, rosbags and the composed nodes loaded in the launcher's process, one came
in the middle of a 60 s ``launch --compose`` flight and took 105 ms, and in a 40 s flight of the
separate processes the launcher had one of 284 ms (gc callbacks, a throw-away hook). The
collector runs one whenever the objects that survived its younger collections have grown by a
quarter: during the flight, in whatever callback was allocating. With ``--compose`` that
callback is the control loop: the command that waited for the 105 ms one came 107 ms after its
odometry, some 50 steps of a 500 Hz loop.

``gc.freeze()`` moves every object tracked at that moment to a permanent generation that
collections skip; objects freed by their reference count still are. :class:`FrozenHeap` freezes
when told (once the run is set up), once more after the first full collection from then on (what
the first callbacks built, chiefly kernels loaded from the cache), and gives everything back to
the collector at its exit (``gc.unfreeze()``), so a caller that goes on (a test calling the
launcher in-process) loses nothing: a reference cycle frozen meanwhile is collected after.
"""

import gc
import time


class FrozenHeap:
    """Context manager: :meth:`freeze` inside it; the exit unfreezes (see module docstring).
    From the freeze on it counts the full collections and their pauses (:meth:`figures`)."""

    def __init__(self):
        self.frozen = 0
        """Objects in the permanent generation after the last freeze (0: none yet)."""
        self._active = False
        self._refrozen = False
        self._started = None
        self.pauses_s = []
        """Wall time of each full collection since :meth:`freeze` [s]."""

    def __enter__(self):
        return self

    def freeze(self):
        """Collect, then freeze everything now tracked; returns how many objects were frozen."""
        gc.collect()
        gc.freeze()
        self._active = True
        self.frozen = gc.get_freeze_count()
        if self._on_gc not in gc.callbacks:
            gc.callbacks.append(self._on_gc)
        return self.frozen

    def _on_gc(self, phase, info):
        """gc callback: time the full collections; freeze once more when the first one after
        :meth:`freeze` has ended."""
        if info['generation'] != 2:
            return
        if phase == 'start':
            self._started = time.perf_counter()
            return
        if self._started is not None:
            self.pauses_s.append(time.perf_counter() - self._started)
            self._started = None
        if not self._refrozen:
            self._refrozen = True
            gc.freeze()
            self.frozen = gc.get_freeze_count()

    def figures(self):
        """``{'full_collections', 'max_pause_ms', 'frozen_objects'}`` since the freeze."""
        return {'full_collections': len(self.pauses_s),
                'max_pause_ms': max(self.pauses_s, default=0.0) * 1e3,
                'frozen_objects': self.frozen}

    def __exit__(self, *exc):
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        if self._active:
            gc.unfreeze()
            self._active = False
        return False
