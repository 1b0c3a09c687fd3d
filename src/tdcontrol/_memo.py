"""A memory of recent results, shared by threads: the last ``entries`` kept, the least recently
used dropped first, and optionally at most ``max_bytes`` in all.

For pure functions whose inputs repeat across the runs of a study (a trajectory's samples, the
shape of ``M_bar``, a scenario's TDE condition): the caller builds the key from the inputs'
values and decides what to copy; a value found is the very object stored.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable

__all__ = ["RecentResults"]


class RecentResults:
    """The most recent ``entries`` results by key (and, given ``nbytes``, no more than
    ``max_bytes`` of them by that measure), least recently used dropped first."""

    def __init__(self, entries: int, *, max_bytes: int | None = None,
                 nbytes: Callable[[object], int] | None = None):
        self.entries = entries
        self.max_bytes = max_bytes
        self._nbytes = nbytes
        self._items: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable):
        """The value stored under ``key`` (now the most recent), or None."""
        with self._lock:
            value = self._items.get(key)
            if value is not None:
                self._items.move_to_end(key)
            return value

    def put(self, key: Hashable, value) -> None:
        """Keep ``value`` under ``key``, dropping the least recently used beyond the bounds."""
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            total = (sum(self._nbytes(v) for v in self._items.values())
                     if self.max_bytes is not None else 0)
            while self._items and (len(self._items) > self.entries
                                   or (self.max_bytes is not None and total > self.max_bytes)):
                _, dropped = self._items.popitem(last=False)
                if self.max_bytes is not None:
                    total -= self._nbytes(dropped)

    def __len__(self) -> int:
        return len(self._items)
