"""Progress on stderr that suits where it goes: on a terminal one line rewritten in place
(``\\r``); in a log, a pipe or a notebook, a new line only every 10% of the work or every
30 s, so that the record stays readable."""

from __future__ import annotations

import sys
import time


class Progress:
    """``update(fraction, text)`` as the work goes, ``close()`` at its end."""

    def __init__(self, stream=None, every: float = 0.1, seconds: float = 30.0):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every, self.seconds = every, seconds
        self.shown, self.last = -1.0, -float("inf")

    def update(self, fraction: float, text: str):
        if self.tty:
            self.stream.write(f"\r{text}   ")
            self.stream.flush()
            return
        now = time.monotonic()
        due = fraction >= self.shown + self.every or now - self.last >= self.seconds
        if (due or fraction >= 1.0) and fraction > self.shown:
            self.stream.write(text + "\n")
            self.stream.flush()
            self.shown, self.last = fraction, now

    def close(self):
        if self.tty:
            self.stream.write("\n")
