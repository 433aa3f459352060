"""Progress of long work: a tqdm bar with an ETA on a terminal, plain lines elsewhere (CI, pipes, logs)."""

from __future__ import annotations

import sys
import time
from datetime import timedelta


def _clock(seconds: float) -> str:
    return str(timedelta(seconds=int(round(seconds))))


class PlainProgress:
    """Progress as whole lines (``desc: 12/40 runs (30 %), 0:01:12 elapsed, ETA 0:02:48``): at the first and
    the last step and whenever ``every_s`` [s] passed since the previous line."""

    def __init__(self, total: int, desc: str = "", unit: str = "it", initial: int = 0, file=None,
                 every_s: float = 10.0, clock=time.monotonic):
        self.total, self.desc, self.unit, self.n = int(total), desc, unit, int(initial)
        self.file = sys.stderr if file is None else file
        self.every_s, self._clock = float(every_s), clock
        self._start, self._start_n = clock(), self.n
        self._last_line: float | None = None
        self._postfix = ""

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:
        """Shown after the counts in the next line (the run being done)."""
        self._postfix = str(text)

    def line(self) -> str:
        """The current state as one line."""
        elapsed = self._clock() - self._start
        share = f" ({100.0 * self.n / self.total:.0f} %)" if self.total else ""
        text = f"{self.desc}: {self.n}/{self.total} {self.unit}{share}, {_clock(elapsed)} elapsed"
        done = self.n - self._start_n
        if done > 0 and self.total and self.n < self.total:
            text += f", ETA {_clock(elapsed / done * (self.total - self.n))}"
        return text + (f" [{self._postfix}]" if self._postfix else "")

    def update(self, n: int = 1) -> None:
        """``n`` more steps done."""
        self.n += int(n)
        now = self._clock()
        if self._last_line is None or now - self._last_line >= self.every_s or self.n >= self.total:
            self._last_line = now
            print(self.line(), file=self.file, flush=True)

    def close(self) -> None:
        """Nothing to tidy: every line is complete."""


def progress_bar(total: int, desc: str = "", unit: str = "it", *, disable: bool = False, initial: int = 0,
                 file=None, **tqdm_options):
    """A tqdm bar when ``file`` (default stderr) is a terminal, else :class:`PlainProgress`; ``disable``: a
    tqdm that prints nothing; ``tqdm_options`` go to tqdm only."""
    from tqdm import tqdm

    stream = sys.stderr if file is None else file
    if disable or getattr(stream, "isatty", lambda: False)():
        return tqdm(total=total, desc=desc, unit=unit, initial=initial, disable=disable, file=stream, **tqdm_options)
    return PlainProgress(total, desc, unit, initial=initial, file=stream)
