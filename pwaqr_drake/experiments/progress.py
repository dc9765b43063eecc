"""Progress of long runs: a heartbeat naming the running stage, and Drake's solver messages.

``pwaqr-drake reproduce`` runs each experiment inside a :class:`Heartbeat`: every
:data:`HEARTBEAT_SECONDS` it prints ``"<experiment>: <stage>, 1 min 20 s elapsed"``, so no
step is silent for long, whatever it runs (a solve, a plant simulation, another module's
loop). An experiment names its stages with :func:`stage` (a no-op outside a heartbeat);
loops with many items also show a tqdm bar (:func:`bar`), and the heartbeat line names the
innermost bar opened inside the block and its count, also of a bar the experiment opened
with plain ``tqdm``. The lines go through ``tqdm.write``, so they do not break a bar being
drawn.

:func:`progress_bar` is the one place that chooses how a bar is drawn: as a widget in
Jupyter when ipywidgets is installed (the ``notebooks`` extra); on a terminal as tqdm's
line, redrawn in place; in Jupyter without ipywidgets, only the outermost bar, on one line
(Jupyter cannot move the cursor up, so nested bars would print a line per update); into a
pipe or a file, nothing (no carriage returns or cursor codes in a log: the heartbeat's
lines say there what runs, with the bars' counts).

A solver called from Python may hold the interpreter lock for its whole solve (measured:
32 s without a line during the MIQP back ends of ``mpc_baseline --full``), and then no
Python thread runs. So the heartbeat also starts a small watchdog process that the thread
tells, several times per interval, what it would print; when the thread has printed nothing
for an interval and the watchdog has not heard from it for half of one, the watchdog prints
the last line itself, with the seconds since. :func:`heartbeat` redraws one tqdm bar during a
long call (its elapsed time), for an experiment that shows one bar.

:class:`SolverNotes` keeps Drake's per-solve INFO lines (e.g. ``Clarabel returns
NumericalError``) off the terminal and counts them instead. Such a solve
is not lost silently: the code that asked for it reads its status, and a solve that is not
"optimal" never certifies anything (the project's rule: every certificate is re-checked
after the solve, and a failed auxiliary solve is never read as "safe").
"""

import logging
import re
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

from tqdm.std import tqdm as tqdm_base

from ..validation import real

#: Seconds between two heartbeat lines.
HEARTBEAT_SECONDS = 15.0

_active: list["Heartbeat"] = []


def elapsed_text(seconds: float) -> str:
    """``seconds`` as ``"12 s"``, ``"1 min 20 s"`` or ``"1 h 2 min"``.

    Parameters
    ----------
    seconds : float
    """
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
        self._thread = self._watchdog = None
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
        printed = time.perf_counter()
        while not self._stop.wait(self.interval / _TICKS):
            line, now = self.line(), time.perf_counter()
            if now - printed >= self.interval * (1 - 0.5 / _TICKS):
                # The line with its newline in one write: another thread's output cannot land
                # between them.
                tqdm_base.write(line + "\n", file=self.file or sys.stderr, end="")
                printed = now
            self._tell_watchdog(line, printed == now)

    def _tell_watchdog(self, line, printed):
        if self._watchdog is None:
            return
        try:
            self._watchdog.stdin.write(f"{int(printed)}\t{line}\n".encode())
            self._watchdog.stdin.flush()
        except OSError:     # it is gone: the thread still prints
            self._watchdog = None

    def _start_watchdog(self):
        """The watchdog process, writing to the same file descriptor (none for a file
        without one)."""
        try:
            descriptor = (self.file or sys.stderr).fileno()
        except (AttributeError, OSError, ValueError):
            return None
        # Its own session: a Ctrl-C at the terminal reaches this process only.
        return subprocess.Popen([sys.executable, "-c", _WATCHDOG, str(self.interval)],
                                stdin=subprocess.PIPE, stdout=descriptor,
                                stderr=subprocess.DEVNULL, start_new_session=True)

    def __enter__(self):
        self._start, self._opened = time.perf_counter(), time.time()
        self._watchdog = self._start_watchdog()
        self._tell_watchdog(self.line(), True)
        self._thread = threading.Thread(target=self._beat, name=f"heartbeat {self.name}",
                                        daemon=True)
        _active.append(self)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        _active.remove(self)
        self._thread.join()
        if self._watchdog is not None:
            self._watchdog.stdin.close()     # it exits at the end of its input
            self._watchdog.wait()
        return False


#: The heartbeat thread tells the watchdog this many times per interval.
_TICKS = 4

#: The watchdog process (``python -c _WATCHDOG interval``): reads ``printed<TAB>line``
#: messages; prints the last line when no line was printed for an interval and no message
#: came for half of one; exits at the end of its input.
_WATCHDOG = """
import os, select, sys, time
interval = float(sys.argv[1])
line, heard = "", time.monotonic()
printed, pending = heard, b""
while True:
    ready = select.select([0], [], [], interval / 8)[0]
    now = time.monotonic()
    if ready:
        data = os.read(0, 65536)
        if not data:
            break
        *messages, pending = (pending + data).split(b"\\n")
        for message in messages:
            flag, _, line = message.decode(errors="replace").partition("\\t")
            heard = now
            if flag == "1":
                printed = now
    elif line and now - printed >= interval and now - heard >= interval / 2:
        os.write(1, f"{line}; still in one call {now - heard:.0f} s later\\n".encode())
        printed = now
"""


def innermost_bar(since: float | None = None) -> str | None:
    """``"description n/total"`` of the open tqdm bar started last (at or after ``since``, a
    ``time.time()``), or None.

    Parameters
    ----------
    since : float, optional
    """
    try:    # tqdm's register of open bars; another thread may be changing it
        bars = [b for b in list(tqdm_base._instances) if not b.disable
                and (since is None or b.start_t >= since)]
    except (AttributeError, RuntimeError):
        return None
    if not bars:
        return None
    latest = max(bars, key=lambda b: b.start_t)
    postfix = f": {latest.postfix}" if getattr(latest, "postfix", None) else ""
    return (f"{latest.desc or 'loop'} {latest.n}" + (f"/{latest.total}" if latest.total else "")
            + postfix)


def stage(text: str) -> None:
    """Name the stage now running for the innermost :class:`Heartbeat` (none: no-op).

    Parameters
    ----------
    text : str
    """
    if _active:
        beat = _active[-1]
        beat.stage = str(text)
        # At once: the stage may be a call that keeps the heartbeat thread from running.
        beat._tell_watchdog(beat.line(), False)


def bar(iterable, description: str, total: int | None = None, **options):
    """:func:`progress_bar` over ``iterable`` that also names the stage (``description``) for
    the heartbeat; closed when the loop ends or leaves.

    Parameters
    ----------
    iterable : iterable
    description : str
    total : int, optional
    **options
        Passed to :func:`progress_bar`.
    """
    stage(description)
    return progress_bar(iterable, desc=description, total=total, leave=False, **options)


def in_notebook() -> bool:
    """Whether this interpreter is a Jupyter kernel (an IPython shell with a kernel)."""
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    return getattr(shell, "kernel", None) is not None


def widgets_available() -> bool:
    """Whether ipywidgets imports (tqdm's widget bars need it)."""
    try:
        import ipywidgets  # noqa: F401
    except ImportError:
        return False
    return True


class _Discard:
    """A file that drops what a bar draws (the bar still counts, for the heartbeat)."""

    def write(self, text):
        return len(text)

    def flush(self):
        pass


def progress_bar(iterable=None, **options) -> tqdm_base:
    """A tqdm bar (arguments as :class:`tqdm.tqdm`) drawn where it can be read: a widget in
    Jupyter with ipywidgets; tqdm's line on a terminal; only the outermost bar in Jupyter
    without ipywidgets; nothing into a pipe or file (module docstring).

    The bar counts in every case, so the heartbeat line names it (:func:`innermost_bar`).

    Parameters
    ----------
    iterable : iterable, optional
    **options
        Keyword arguments of :class:`tqdm.tqdm`.
    """
    notebook = in_notebook()
    if notebook and widgets_available():
        from tqdm.notebook import tqdm as widget_bar

        return widget_bar(iterable, **options)
    target = options.get("file") or sys.stderr
    try:
        terminal = target.isatty()
    except (AttributeError, ValueError):
        terminal = False
    drawing = [b for b in list(tqdm_base._instances) if not b.disable
               and not isinstance(b.fp, _Discard)]
    if not terminal and not (notebook and not drawing):
        options["file"] = _Discard()
    return tqdm_base(iterable, **options)


class SolverNotes:
    """Counts, per kind, the INFO lines of the ``"drake"`` logger matching ``patterns``,
    which are dropped while any :class:`SolverNotes` block is open (warnings and errors
    always pass).

    The default patterns are Drake's per-solve lines (``"<Solver> returns <status>"``, e.g.
    ``Clarabel returns NumericalError``) and the Meshcat server's address (dead once the run
    ends: the recordings are standalone HTML files). Blocks nest: one filter on the logger
    counts a dropped line in every open block (an experiment's own count inside
    ``reproduce``'s). :meth:`summary` says what was dropped.

    Parameters
    ----------
    patterns : default PATTERNS
    """

    #: ``(pattern, what it means)`` of the lines dropped by default.
    PATTERNS = (
        (r"^\w+ returns \w+", "solver status lines (each solve's status is read by the "
                              "code that asked for it; a solve that is not optimal "
                              "certifies nothing)"),
        (r"^Meshcat listening for connections", "Meshcat server addresses (the recordings "
                                                "are written as HTML files)"),
    )

    def __init__(self, patterns=PATTERNS):
        self.patterns = tuple((re.compile(pattern), meaning) for pattern, meaning in patterns)
        self.counts = Counter()

    @property
    def count(self) -> int:
        """The lines dropped in this block."""
        return sum(self.counts.values())

    def meaning(self, message: str) -> str | None:
        """What a matching ``message`` means, None if it does not match.

        Parameters
        ----------
        message : str
        """
        return next((meaning for pattern, meaning in self.patterns if pattern.search(message)),
                    None)

    def summary(self) -> str:
        """``"12 solver status lines (...)"`` per kind dropped, ``""`` if none."""
        return "; ".join(f"{count} {meaning}" for meaning, count in self.counts.items())

    def __enter__(self):
        if not _notes:
            logging.getLogger("drake").addFilter(_drop_solver_notes)
        _notes.append(self)
        return self

    def __exit__(self, *exc):
        _notes.remove(self)
        if not _notes:
            logging.getLogger("drake").removeFilter(_drop_solver_notes)
        return False


_notes: list[SolverNotes] = []


def _drop_solver_notes(record: logging.LogRecord) -> bool:
    """The one filter of the open :class:`SolverNotes` blocks."""
    if record.levelno > logging.INFO:
        return True
    message, dropped = record.getMessage(), False
    for notes in _notes:
        meaning = notes.meaning(message)
        if meaning is not None:
            notes.counts[meaning] += 1
            dropped = True
    return not dropped


@contextmanager
def solver_notes_counted() -> Iterator[SolverNotes]:
    """A :class:`SolverNotes` block with the default patterns; yields it."""
    with SolverNotes() as notes:
        yield notes


#: Seconds between redraws of a bar by :func:`heartbeat`.
HEARTBEAT_PERIOD = 5.0


@contextmanager
def heartbeat(bar, period: float = HEARTBEAT_PERIOD) -> Iterator[None]:
    """Redraw ``bar`` (a tqdm bar: its elapsed time) every ``period`` seconds while the block
    runs, so that a bar does not sit still during a long call.

    Parameters
    ----------
    bar : tqdm
    period : float, default HEARTBEAT_PERIOD
    """
    stop = threading.Event()

    def beat():
        while not stop.wait(period):
            bar.refresh()

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
