"""ROS domain ids held with lock files: two holders never get the same id; a closed one frees it."""

import pytest

from quad_fntsmc.domain import DOMAINS, lock_domain_id


def test_held_ids_are_distinct_and_freed_on_close(tmp_path):
    first, h1 = lock_domain_id(tmp_path, start=41)
    second, h2 = lock_domain_id(tmp_path, start=41)
    assert (first, second) == (DOMAINS[41], DOMAINS[42])
    h1.close()
    again, h3 = lock_domain_id(tmp_path, start=41)
    assert again == first
    h2.close()
    h3.close()


def test_all_taken_is_an_error(tmp_path):
    handles = [lock_domain_id(tmp_path)[1] for _ in DOMAINS]
    try:
        with pytest.raises(RuntimeError, match='no free ROS domain id in 1..100'):
            lock_domain_id(tmp_path)
    finally:
        for h in handles:
            h.close()
