"""A minimal progress bar on stderr (no dependency): ``for x in progress(items, "replays"):``."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], label: str, total: int | None = None, enabled: bool = True):
    if total is None:
        try:
            total = len(items)  # type: ignore[arg-type]
        except TypeError:
            total = None
    return _Bar(items, label, total, enabled)


class _Bar:
    def __init__(self, items, label, total, enabled) -> None:
        self.items, self.label, self.total = items, label, total
        self.enabled = enabled and sys.stderr is not None
        self.tty = self.enabled and sys.stderr.isatty()

    def __iter__(self) -> Iterator:
        t0 = time.perf_counter()
        n = 0
        for n, item in enumerate(self.items, 1):
            yield item
            self._show(n, time.perf_counter() - t0, final=False)
        self._show(n, time.perf_counter() - t0, final=True)

    def _show(self, n: int, elapsed: float, final: bool) -> None:
        if not self.enabled or (not self.tty and not final):
            return
        if self.total:
            width = 24
            filled = int(width * n / self.total)
            bar = "#" * filled + "-" * (width - filled)
            msg = f"  {self.label:<28} [{bar}] {n}/{self.total} {elapsed:6.1f} s"
        else:
            msg = f"  {self.label:<28} {n} {elapsed:6.1f} s"
        end = "\n" if final else ""
        print(("\r" if self.tty else "") + msg, end=end, file=sys.stderr, flush=True)
