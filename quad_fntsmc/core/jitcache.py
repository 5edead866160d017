"""Point numba's on-disk cache at a folder keyed by the hash of every core source file.

numba invalidates a cached function only when *its own* file changes, not when a kernel it
calls (in another file) changes, so a stale ``sim.simulate_one`` could keep old controller code.
Keying the cache folder by the content of all core sources makes every edit start a fresh
cache. ``$NUMBA_CACHE_DIR``, when set by the user, is respected as is.
"""

import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path

PRUNE_AFTER_S = 14 * 24 * 3600.0
"""Cache folders of other source versions unused for this long [s] are removed."""


def cache_dir():
    """The cache folder for the current core sources (not created)."""
    digest = hashlib.sha1()
    for path in sorted(Path(__file__).resolve().parent.glob('*.py')):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    if not os.access(os.path.dirname(base) if not os.path.exists(base) else base, os.W_OK):
        base = tempfile.gettempdir()
    return os.path.join(base, 'quad_fntsmc', 'numba-' + digest.hexdigest()[:16])


def prune(current, max_age_s=PRUNE_AFTER_S):
    """Remove sibling ``numba-*`` folders (other source versions) not touched for ``max_age_s``."""
    parent = os.path.dirname(current)
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return
    now = time.time()
    for entry in entries:
        if (entry.name.startswith('numba-') and entry.path != current and entry.is_dir()
                and now - entry.stat().st_mtime > max_age_s):
            shutil.rmtree(entry.path, ignore_errors=True)


def configure():
    """Set numba's cache folder before any kernel is compiled (idempotent)."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return os.environ['NUMBA_CACHE_DIR']
    import numba
    path = cache_dir()
    numba.config.CACHE_DIR = path
    os.environ['NUMBA_CACHE_DIR'] = path    # child processes (nodes) share it
    prune(path)
    return path


configure()
