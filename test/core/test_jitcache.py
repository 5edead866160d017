"""The numba cache folder follows the core sources, and stale folders are pruned."""

import os
import time

from quad_fntsmc.core import jitcache


def test_cache_folder_is_keyed_by_the_sources():
    path = jitcache.cache_dir()
    assert os.path.basename(path).startswith('numba-')
    assert jitcache.cache_dir() == path            # stable for unchanged sources


def test_prune_removes_only_old_other_versions(tmp_path):
    current = tmp_path / 'numba-current'
    old = tmp_path / 'numba-old'
    recent = tmp_path / 'numba-recent'
    other = tmp_path / 'unrelated'
    for d in (current, old, recent, other):
        d.mkdir()
    past = time.time() - 2 * jitcache.PRUNE_AFTER_S
    os.utime(old, (past, past))
    os.utime(current, (past, past))
    os.utime(other, (past, past))
    jitcache.prune(str(current))
    assert not old.exists()
    assert current.exists() and recent.exists() and other.exists()
