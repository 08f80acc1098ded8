"""Progress display: one status line on a terminal, silent otherwise (or with --quiet)."""

from __future__ import annotations

import sys
import time


class NullProgress:
    def start(self, graph):
        pass

    def item_started(self, key: str):
        pass

    def item_done(self, key: str, status: str):
        pass

    def node_started(self, key: str, node: str):
        pass

    def finish(self):
        pass


class LineProgress(NullProgress):
    """``[paper] 3 items (1 failed) · now: bunny · embed · 12.4 s`` rewritten in place on a TTY."""

    def __init__(self, stream=None, min_interval: float = 0.1):
        self.stream = stream or sys.stderr
        self.min_interval = min_interval
        self.done = self.failed = 0
        self.name = ""
        self.t0 = time.perf_counter()
        self._last = 0.0

    def start(self, graph):
        self.name = graph.name
        self.t0 = time.perf_counter()

    def _draw(self, now: str, force: bool = False):
        t = time.perf_counter()
        if not force and t - self._last < self.min_interval:
            return
        self._last = t
        failed = f" ({self.failed} failed)" if self.failed else ""
        line = f"[{self.name}] {self.done} items{failed} · {now} · {t - self.t0:.1f} s"
        self.stream.write("\r\x1b[2K" + line[:200])
        self.stream.flush()

    def item_started(self, key: str):
        self._draw(f"now: {key}", force=True)

    def node_started(self, key: str, node: str):
        self._draw(f"now: {key} · {node}")

    def item_done(self, key: str, status: str):
        self.done += 1
        self.failed += status != "ok"
        self._draw(f"done: {key}")

    def finish(self):
        self._draw("finished", force=True)
        self.stream.write("\n")
        self.stream.flush()


def make_progress(quiet: bool, stream=None):
    stream = stream or sys.stderr
    if quiet or not getattr(stream, "isatty", lambda: False)():
        return NullProgress()
    return LineProgress(stream)
