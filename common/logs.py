"""Logging set-up and a rate limit for warnings that a flood could repeat."""

from __future__ import annotations

import logging
import sys
import time
from collections import Counter


def setup_logging(level: int = logging.INFO) -> None:
    # What the format does not show is not gathered (the logging HOWTO's "Optimization"):
    # a spawn storm logs a line per body, and each record's cost is on the request's path.
    logging._srcfile = None
    logging.logThreads = logging.logProcesses = logging.logMultiprocessing = False
    if hasattr(logging, "logAsyncioTasks"):
        logging.logAsyncioTasks = False
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(name)s: %(message)s", datefmt="%H:%M:%S")


class RateLimitedLog:
    """Logs a kind of warning the first time, then at most once per ``period`` seconds."""

    def __init__(self, logger: logging.Logger, period: float = 10.0):
        self.logger = logger
        self.period = period
        self._last: dict[str, float] = {}

    def due(self, kind: str) -> bool:
        """Whether a warning of this kind would be logged now."""
        last = self._last.get(kind)
        return last is None or time.monotonic() - last >= self.period

    def warning(self, kind: str, message: str, count: int, exc_info=None) -> None:
        now = time.monotonic()
        last = self._last.get(kind)
        if last is None or now - last >= self.period:
            self._last[kind] = now
            self.logger.warning("%s (%d so far)", message, count, exc_info=exc_info)


MAX_DETAIL = 300  # characters of a rejection's detail (which may quote the input) in a log line


class Rejections:
    """Counts of refused inputs, by reason; logged once in a while, never raised."""

    def __init__(self, logger: logging.Logger, period: float = 10.0):
        self.counts: Counter = Counter()
        self.log = RateLimitedLog(logger, period)

    def count(self, reason: str, detail) -> None:
        """Count one; ``detail`` (a str, or a function making one: a flood of rejections
        then costs no formatting) is logged at most once per period and reason."""
        self.counts[reason] += 1
        if not self.log.due(reason):
            return
        if callable(detail):
            detail = detail()
        if len(detail) > MAX_DETAIL:  # a 10 MB input must not make a 10 MB log line
            detail = f"{detail[:MAX_DETAIL]}... ({len(detail)} chars)"
        self.log.warning(reason, f"rejected ({reason}): {detail}", self.counts[reason])
