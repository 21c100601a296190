"""Live progress of a long run (collection, training, level 4): a rich bar on a terminal, and one
log line every `log_every_s` otherwise, with units done, rates so far and an ETA.

    with RunProgress("level 4", total=40, unit="episodes") as p:
        p.advance(2, success=1, collision=0)   # counts of the 2 units just done

Counts are summed and shown as a fraction of the units done ("success 58%"); `info` is shown as
it is (a loss, say).
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from typing import Any

log = logging.getLogger("jepa_shield.progress")


class RunProgress:
    def __init__(
        self,
        label: str,
        total: int,
        unit: str = "episodes",
        *,
        completed: int = 0,
        enabled: bool = True,
        log_every_s: float = 30.0,
        tty: bool | None = None,  # None: rich's own terminal detection
    ) -> None:
        self.label, self.total, self.unit = label, total, unit
        self.done, self.start_done = completed, completed
        self.enabled, self.log_every_s = enabled, log_every_s
        self.counts: Counter[str] = Counter()
        self.info = ""
        self._tty = tty
        self._bar: Any = None
        self._t0 = self._last_log = time.monotonic()

    def __enter__(self) -> RunProgress:
        if not self.enabled:
            return self
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        console = Console(stderr=True)
        if self._tty if self._tty is not None else console.is_terminal:
            self._bar = Progress(
                TextColumn(f"[bold]{self.label}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"),
                console=console,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task(
                self.label, total=self.total, completed=self.done, info=""
            )
        return self

    def advance(self, n: int = 1, info: str | None = None, **counts: float) -> None:
        self.done += n
        self.counts.update(counts)
        if info is not None:
            self.info = info
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done, info=self._rates())
        elif time.monotonic() - self._last_log >= self.log_every_s:
            self._last_log = time.monotonic()
            log.info("%s", self.line())

    def line(self) -> str:
        """One line: `level 4: 12/40 episodes (30%), 0.21 episodes/s, success 58%, ETA 2m13s`."""
        elapsed = time.monotonic() - self._t0
        rate = (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0
        left = self.total - self.done
        eta = _duration(left / rate) if rate > 0 else "unknown"
        pct = f" ({100 * self.done / self.total:.0f}%)" if self.total else ""
        parts = [
            f"{self.label}: {self.done}/{self.total} {self.unit}{pct}",
            f"{rate:.3g} {self.unit}/s",
        ]
        if self._rates():
            parts.append(self._rates())
        parts.append(f"ETA {eta}" if left > 0 else f"done in {_duration(elapsed)}")
        return ", ".join(parts)

    def _rates(self) -> str:
        n = self.done - self.start_done
        rates = [f"{k} {v / n:.0%}" for k, v in self.counts.items()] if n else []
        return ", ".join([*rates, *([self.info] if self.info else [])])

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(None, None, None)
        elif self.enabled:
            log.info("%s", self.line())


def _duration(seconds: float) -> str:
    h, rem = divmod(round(seconds), 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{sec:02d}s" if m else f"{sec}s"
