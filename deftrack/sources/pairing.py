"""Pair two time-stamped streams (colour, depth) one item at a time, with bounded memory.

Items arrive roughly in time order. A head item is paired with the other stream's head when their
stamps are within the tolerance and the next item of its own stream would not be a closer partner;
items that can never be paired are counted, never dropped silently.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

COLOR, DEPTH = 0, 1

log = logging.getLogger(__name__)


@dataclass
class Stamped:
    stamp_s: float
    payload: Any


class StreamPairer:
    """Feed items with :meth:`push`, collect ``(color, depth)`` pairs; call :meth:`finish` at the end.

    ``max_pending`` bounds each stream's queue (the memory held); when it is reached the oldest
    decision is taken with what is known.
    """

    def __init__(self, tolerance_s: float, max_pending: int = 4) -> None:
        self.tolerance_s = tolerance_s
        self.max_pending = max_pending
        self._queues: tuple[deque[Stamped], deque[Stamped]] = (deque(), deque())
        self.unpaired = [0, 0]

    @property
    def unpaired_color(self) -> int:
        return self.unpaired[COLOR]

    @property
    def unpaired_depth(self) -> int:
        return self.unpaired[DEPTH]

    def push(self, stream: int, item: Stamped) -> Iterator[tuple[Stamped, Stamped]]:
        """Add an item of ``COLOR`` or ``DEPTH``; yields the pairs this completes."""
        self._queues[stream].append(item)
        yield from self._match(final=False)

    def finish(self) -> Iterator[tuple[Stamped, Stamped]]:
        """No more items: pair what can be paired, count the rest."""
        yield from self._match(final=True)
        for s in (COLOR, DEPTH):
            self.unpaired[s] += len(self._queues[s])
            self._queues[s].clear()

    def _match(self, final: bool) -> Iterator[tuple[Stamped, Stamped]]:
        qc, qd = self._queues
        while qc and qd:
            # a: the earlier head; b: the other stream's head (its nearest possible partner).
            a_s = COLOR if qc[0].stamp_s <= qd[0].stamp_s else DEPTH
            qa, qb = self._queues[a_s], self._queues[1 - a_s]
            a, b = qa[0], qb[0]
            gap = b.stamp_s - a.stamp_s
            if gap > self.tolerance_s:
                qa.popleft()
                self.unpaired[a_s] += 1
                continue
            if len(qa) > 1:
                if abs(qa[1].stamp_s - b.stamp_s) < gap:
                    qa.popleft()
                    self.unpaired[a_s] += 1
                    continue
            elif not final and len(qb) < self.max_pending:
                # The next item of a's stream may still be a closer partner for b.
                return
            qa.popleft()
            qb.popleft()
            yield (a, b) if a_s == COLOR else (b, a)
        # One stream has stopped (or lags): keep only the newest few of the other.
        for s in (COLOR, DEPTH):
            q = self._queues[s]
            while not self._queues[1 - s] and len(q) > self.max_pending:
                q.popleft()
                self.unpaired[s] += 1

    def warn_if_lossy(self, name: str) -> None:
        """Log (warning) how many items found no partner, if any."""
        if self.unpaired_color or self.unpaired_depth:
            log.warning(
                "%s: %d colour and %d depth images had no partner within %.3f s and were skipped",
                name, self.unpaired_color, self.unpaired_depth, self.tolerance_s,
            )
