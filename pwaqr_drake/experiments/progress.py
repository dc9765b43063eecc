"""Progress of long runs: a heartbeat naming the running stage, and Drake's solver messages.

``pwaqr-drake reproduce`` runs each experiment inside a :class:`Heartbeat`: every
:data:`HEARTBEAT_SECONDS` it prints ``"<experiment>: <stage>, 1 min 20 s elapsed"``, so no
step is silent for long, whatever it runs (a solve, a plant simulation, another module's
loop). An experiment names its stages with :func:`stage` (a no-op outside a heartbeat);
loops with many items also show a tqdm bar (:func:`bar`), and the heartbeat line names the
innermost bar opened inside the block and its count, also of a bar the experiment opened
with plain ``tqdm``. The lines go through ``tqdm.write``, so they do not break a bar being
drawn.

:class:`SolverMessages` is the logging filter that keeps Drake's per-solve INFO lines (e.g.
``Clarabel returns NumericalError``) off the terminal and counts them instead. Such a solve
is not lost silently: the code that asked for it reads its status, and a solve that is not
"optimal" never certifies anything (the project's rule: every certificate is re-checked
after the solve, and a failed auxiliary solve is never read as "safe").
"""

import logging
import re
import sys
import threading
import time
from collections import Counter

from tqdm.auto import tqdm
from tqdm.std import tqdm as tqdm_base

from ..validation import real

#: Seconds between two heartbeat lines.
HEARTBEAT_SECONDS = 15.0

_active: list["Heartbeat"] = []


def elapsed_text(seconds: float) -> str:
    """``seconds`` as ``"12 s"``, ``"1 min 20 s"`` or ``"1 h 2 min"``."""
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60} min"


class Heartbeat:
    """Print ``"<name>: <stage>, <elapsed> elapsed"`` every ``interval`` seconds while the
    ``with`` block runs (from a daemon thread, to ``file``, standard error by default).

    Parameters
    ----------
    name : str
        What runs (the experiment).
    interval : float
        Seconds between lines (> 0).
    file : file-like, optional

    Examples
    --------
    >>> with Heartbeat("four_cell", interval=15):   # doctest: +SKIP
    ...     stage("SDP1")
    ...     ...
    """

    def __init__(self, name: str, interval: float = HEARTBEAT_SECONDS, file=None):
        self.name = str(name)
        self.interval = real(interval, "interval", lower=0.0, strict=True)
        self.file = file
        self.stage = "running"
        self._stop = threading.Event()
        self._thread = None
        self._start = None
        self._opened = None

    @property
    def elapsed(self) -> float:
        """Seconds since the block began."""
        return time.perf_counter() - self._start

    def line(self) -> str:
        """The line printed now: the stage, the innermost bar opened inside the block
        (``description count/total``) and the time elapsed."""
        loop = innermost_bar(self._opened)
        where = (self.stage if loop is None else loop if loop.startswith(self.stage)
                 else f"{self.stage} ({loop})")
        return f"{self.name}: {where}, {elapsed_text(self.elapsed)} elapsed"

    def _beat(self):
        while not self._stop.wait(self.interval):
            tqdm.write(self.line(), file=self.file or sys.stderr)

    def __enter__(self):
        self._start, self._opened = time.perf_counter(), time.time()
        self._thread = threading.Thread(target=self._beat, name=f"heartbeat {self.name}",
                                        daemon=True)
        _active.append(self)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        _active.remove(self)
        self._thread.join()
        return False


def innermost_bar(since: float | None = None) -> str | None:
    """``"description n/total"`` of the open tqdm bar started last (at or after ``since``, a
    ``time.time()``), or None."""
    try:    # tqdm's register of open bars; another thread may be changing it
        bars = [b for b in list(tqdm_base._instances) if not b.disable
                and (since is None or b.start_t >= since)]
    except (AttributeError, RuntimeError):
        return None
    if not bars:
        return None
    latest = max(bars, key=lambda b: b.start_t)
    return f"{latest.desc or 'loop'} {latest.n}" + (f"/{latest.total}" if latest.total else "")


def stage(text: str) -> None:
    """Name the stage now running for the innermost :class:`Heartbeat` (none: no-op)."""
    if _active:
        _active[-1].stage = str(text)


def bar(iterable, description: str, total: int | None = None, **options):
    """``tqdm(iterable)`` that also names the stage (``description``) for the heartbeat;
    closed when the loop ends or leaves."""
    stage(description)
    return tqdm(iterable, desc=description, total=total, leave=False, **options)


class SolverMessages(logging.Filter):
    """A filter for the ``"drake"`` logger that drops its INFO lines matching ``patterns``
    and counts them per pattern (:attr:`counts`); warnings and errors always pass.

    The default patterns are Drake's per-solve lines (``"<Solver> returns <status>"``) and
    the Meshcat server's address (dead once the run ends: the recordings are standalone
    HTML files). :meth:`summary` says what was dropped.

    Use it as a context manager: it is attached to ``logging.getLogger("drake")`` inside the
    ``with`` block.
    """

    #: ``(pattern, what it means)`` of the lines dropped by default.
    PATTERNS = (
        (r"^\w+ returns \w+", "solver status lines (each solve's status is read by the code "
                              "that asked for it; a solve that is not optimal certifies "
                              "nothing)"),
        (r"^Meshcat listening for connections", "Meshcat server addresses (the recordings "
                                                "are written as HTML files)"),
    )

    def __init__(self, patterns=PATTERNS):
        super().__init__("drake")
        self.patterns = tuple((re.compile(pattern), meaning) for pattern, meaning in patterns)
        self.counts = Counter()

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno > logging.INFO:
            return True
        message = record.getMessage()
        for pattern, meaning in self.patterns:
            if pattern.search(message):
                self.counts[meaning] += 1
                return False
        return True

    def summary(self) -> str:
        """``"12 solver status lines (...)"`` per kind dropped, ``""`` if none."""
        return "; ".join(f"{count} {meaning}" for meaning, count in self.counts.items())

    def __enter__(self):
        logging.getLogger("drake").addFilter(self)
        return self

    def __exit__(self, *exc):
        logging.getLogger("drake").removeFilter(self)
        return False
