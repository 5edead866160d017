"""A process exit that needs no Python thread: a POSIX timer whose expiry calls ``_exit(code)``.

Why: a stopping node's teardown ends in rclpy's ``Node.destroy_node`` (rcl_node_fini, then the
DDS participant's deletion), which holds the GIL for as long as it runs. Fast DDS 2.14.5 can
deadlock there (``benchmarks/stress_lifecycle.py --dump``, gdb): ``rmw_fastrtps``'s
``destroy_participant`` calls ``DomainParticipant::set_listener``, which waits for the discovery
callbacks in progress to end, while one of them (``onReaderDiscovery``, a peer's reader being
removed as the whole graph stops) is blocked on a mutex and never ends (the stacks do not show
who holds it). Nothing in the process then runs Python again: the stop-signal thread was seen
waiting for the GIL. A timer made with ``timer_create(SIGEV_THREAD)`` runs its notify function in a new
C thread of the C library, so ``_exit`` is reached whatever holds the GIL.

Linux with glibc (``timer_create`` in libc from glibc 2.34, in librt before). Elsewhere
:func:`exit_after` returns False and does nothing.
"""

import ctypes
import ctypes.util

CLOCK_MONOTONIC = 1
SIGEV_THREAD = 2


class _SigEvent(ctypes.Structure):
    """``struct sigevent`` of glibc on 64-bit Linux (64 bytes), its SIGEV_THREAD member."""

    _fields_ = [('value', ctypes.c_void_p),         # union sigval: the notify function's argument
                ('signo', ctypes.c_int),
                ('notify', ctypes.c_int),
                ('function', ctypes.c_void_p),      # void (*)(union sigval)
                ('attribute', ctypes.c_void_p),     # pthread_attr_t *
                ('_pad', ctypes.c_int * 8)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [('sec', ctypes.c_long), ('nsec', ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [('interval', _TimeSpec), ('value', _TimeSpec)]


_ARMED = []
"""The timers made (their ids and events stay referenced for the process's life)."""


def _libc():
    """(the C library, timer_create's library) or None when either is missing."""
    if ctypes.sizeof(_SigEvent) != 64 or ctypes.sizeof(ctypes.c_void_p) != 8:
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if hasattr(libc, 'timer_create') and hasattr(libc, '_exit'):
            return libc, libc
        path = ctypes.util.find_library('rt')
        rt = ctypes.CDLL(path, use_errno=True) if path else None
        if rt is not None and hasattr(rt, 'timer_create') and hasattr(libc, '_exit'):
            return libc, rt
    except OSError:
        pass
    return None


def exit_after(seconds, code):
    """Arm a one-shot timer: ``seconds`` [s, > 0] of monotonic time from now, the process ends
    with ``_exit(code)`` (no exit handlers, no flushing of Python's buffers: flush them first),
    unless it has ended before. Returns True when armed, False where it cannot be (not glibc on
    64-bit Linux, or the C library refused: nothing is armed then)."""
    libs = _libc()
    if libs is None:
        return False
    libc, rt = libs
    event = _SigEvent(value=int(code) & 0xFF, notify=SIGEV_THREAD,
                      function=ctypes.cast(libc._exit, ctypes.c_void_p).value)
    timer = ctypes.c_void_p()
    if rt.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return False
    whole = int(seconds)
    spec = _ITimerSpec(value=_TimeSpec(whole, int((seconds - whole) * 1e9)))
    if rt.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
        rt.timer_delete(timer)
        return False
    _ARMED.append((timer, event))
    return True
