"""The memory of recent results (``tdcontrol._memo``): kept by key, the least recently used
dropped first beyond its entries or its bytes."""

from __future__ import annotations

import threading

import numpy as np

from tdcontrol._memo import RecentResults


def test_the_least_recently_used_goes_first():
    memo = RecentResults(2)
    memo.put("a", 1)
    memo.put("b", 2)
    assert memo.get("a") == 1  # now the most recent
    memo.put("c", 3)
    assert memo.get("b") is None and memo.get("a") == 1 and memo.get("c") == 3
    assert len(memo) == 2
    memo.put("a", 4)  # a new value for a key kept
    assert memo.get("a") == 4 and len(memo) == 2


def test_none_kept_keeps_none():
    memo = RecentResults(0)
    memo.put("a", 1)
    assert memo.get("a") is None and len(memo) == 0


def test_a_byte_bound_drops_the_oldest_until_the_rest_fits():
    memo = RecentResults(10, max_bytes=2000, nbytes=lambda a: a.nbytes)
    for k in range(3):
        memo.put(k, np.zeros(100))  # 800 bytes each
    assert len(memo) == 2 and memo.get(0) is None and memo.get(1) is not None
    memo.put("big", np.zeros(300))  # 2400 bytes: more than the bound, dropped with the rest
    assert len(memo) == 0


def test_threads_share_it():
    memo = RecentResults(1000)

    def work(i):
        for k in range(200):
            memo.put((i, k), k)
            assert memo.get((i, k)) == k

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(memo) == 800
