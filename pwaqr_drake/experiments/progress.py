"""Progress of the long experiments: tqdm bars that are never silent, and Drake's solver notes.

A synthesis solve of the box Valkyrie can take a minute without returning to Python, so a
tqdm bar that redraws only when it advances would sit still. :func:`heartbeat` redraws a bar
(its elapsed time) from a background thread every few seconds while such a call runs.

Drake reports through Python's ``logging`` (logger ``"drake"``) at INFO level when one of
its solvers ends without a solution, e.g. ``Clarabel returns NumericalError``. The callers
here already read such a result as a failed solve (an infeasible or failed synthesis rung,
a failed branch-and-bound node, a dropped SOCP), never as a certificate, so the note adds
nothing to the report and only breaks the bars: :func:`solver_notes_counted` drops these
records and counts them instead (:attr:`SolverNotes.count`), so that a report can say how
many there were.
"""

import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: Seconds between redraws of a bar by :func:`heartbeat`.
HEARTBEAT_PERIOD = 5.0


@contextmanager
def heartbeat(bar, period: float = HEARTBEAT_PERIOD) -> Iterator[None]:
    """Redraw ``bar`` (a tqdm bar) every ``period`` seconds while the block runs."""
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


class SolverNotes(logging.Filter):
    """A filter for the ``"drake"`` logger that drops the INFO notes of a solver ending
    without a solution (messages starting with one of ``prefixes``) and counts them."""

    def __init__(self, prefixes: tuple[str, ...] = ("Clarabel returns",)) -> None:
        super().__init__()
        self.prefixes, self.count = tuple(prefixes), 0

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno == logging.INFO and str(record.msg).startswith(self.prefixes):
            self.count += 1
            return False
        return True


@contextmanager
def solver_notes_counted() -> Iterator[SolverNotes]:
    """Install a :class:`SolverNotes` on the ``"drake"`` logger for the block; yields it."""
    notes = SolverNotes()
    logger = logging.getLogger("drake")
    logger.addFilter(notes)
    try:
        yield notes
    finally:
        logger.removeFilter(notes)
