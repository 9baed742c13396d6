"""A rank's crack events as they are recorded: `EventBuffer`, rows of the event record of
`pdem.fields` (step, time, kind, mode, interface id, position, ...) in one growing array.
"""

from __future__ import annotations

import numpy as np

from ..fields import EVENT_KEYS, EVENT_RECORD


class EventBuffer:
    """A rank's crack events: rows of `fields.EVENT_RECORD` (the columns of
    `fields.EVENT_FIELDS`) in one NumPy array that grows by doubling, so that adding rows
    costs amortised O(1) per row; the rows stay in the order they were added.

    ``buf["step"]`` is the column of the rows held (a view, valid until the next `add`);
    ``buf.rows(start)`` the rows from index ``start`` (a view, likewise)."""

    MIN_CAPACITY = 256

    def __init__(self, rows: np.ndarray | None = None):
        self._data = np.empty(0, dtype=EVENT_RECORD)
        self.n = 0
        if rows is not None:
            self.append(rows)

    def __len__(self) -> int:
        return self.n

    @property
    def capacity(self) -> int:
        return len(self._data)

    @property
    def nbytes(self) -> int:
        return self._data.nbytes

    def add(self, count: int) -> np.ndarray:
        """``count`` new rows at the end, uninitialised, as a view to fill (valid until the
        next `add`)."""
        need = self.n + int(count)
        if need > len(self._data):
            grown = np.empty(max(need, 2 * len(self._data), self.MIN_CAPACITY), dtype=EVENT_RECORD)
            grown[:self.n] = self._data[:self.n]
            self._data = grown
        view = self._data[self.n:need]
        self.n = need
        return view

    def append(self, rows: np.ndarray):
        """Add ``rows`` (a structured array with the fields of `fields.EVENT_RECORD`)."""
        view = self.add(len(rows))
        for key in EVENT_KEYS:
            view[key] = rows[key]

    def rows(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """The rows ``start`` to ``stop`` (default: all held; never past them), a view."""
        return self._data[start:self.n if stop is None else min(stop, self.n)]

    def __getitem__(self, key: str) -> np.ndarray:
        return self._data[key][:self.n]
