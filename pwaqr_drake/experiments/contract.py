"""What every experiment module is: ``run(out_dir, size) -> frozen result`` and ``rows(result)``.

An experiment module (:data:`MODULES`) has

* ``run(out_dir, size=DEFAULT_SIZE, ...)``: runs at one of the :class:`Size` values, writes
  its figures and JSON into ``out_dir`` and returns a frozen result (a dataclass declared
  ``frozen=True, eq=False``); further keywords are its own (an executor, layouts, solvers);
* ``rows(result) -> list`` of :class:`~.report.Row`: its numbers, beside the paper's where
  the paper gives them.

:mod:`pwaqr_drake.reproduce` runs some of them, ``benchmarks/`` are command lines over them,
and ``tests/test_experiment_contract.py`` checks that each meets the contract. An experiment
that measures (times, counts) rather than reproduces returns a :class:`Measurement`: its JSON
document, read-only, and where it was written.
"""

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from types import MappingProxyType

from ..errors import OptionError
from ..records import CompactRepr


class Size(Enum):
    """How much of an experiment runs.

    ``QUICK`` is the default everywhere (``run``, ``pwaqr-drake reproduce``, the benchmarks'
    ``--quick``): the whole job in minutes, large enough to show the point; ``FULL`` is the
    long sweeps (``reproduce --full``, the benchmarks without ``--quick``).
    """

    QUICK = "quick"
    FULL = "full"


#: The size of every ``run`` when none is given.
DEFAULT_SIZE = Size.QUICK

#: Every experiment module, by its path in :mod:`pwaqr_drake.experiments`.
MODULES = ("cartpole", "four_cell", "contact_walls", "certified_regions", "pwa_controller",
           "mpc_baseline", "mpc_vs_sdp", "law_step", "synthesis_scaling", "lcs_benchmarks",
           "synthesis_growth",
           "box_valkyrie.recovery", "box_valkyrie.synthesis_time", "box_valkyrie.push_envelope",
           "box_valkyrie.robust_mpc", "box_valkyrie.robust_runs", "box_valkyrie.robust_price")


def experiment_size(size: Size | str) -> Size:
    """``size`` as a :class:`Size` (a member, or its value ``"quick"`` / ``"full"``).

    Parameters
    ----------
    size : Size or str

    Raises
    ------
    OptionError
        Neither a :class:`Size` nor the value of one.
    """
    if isinstance(size, Size):
        return size
    try:
        return Size(size)
    except ValueError:
        raise OptionError(f"size must be one of {', '.join(s.value for s in Size)} (a Size); "
                          f"got {size!r}") from None


def read_only(value):
    """``value`` with every mapping made a read-only view and every list a tuple (deep).

    Parameters
    ----------
    value : object
        A JSON-like document.
    """
    if isinstance(value, Mapping):
        return MappingProxyType({key: read_only(item) for key, item in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(read_only(item) for item in value)
    return value


@dataclass(frozen=True, eq=False, repr=False)
class Measurement(CompactRepr):
    """The result of a measuring experiment: its JSON document and the file holding it.

    Attributes
    ----------
    experiment : str
        The module's path in :mod:`pwaqr_drake.experiments`.
    size : Size
    document : mapping
        The document written to ``json``, read-only (:func:`read_only`).
    json : Path
    """

    experiment: str
    size: Size
    document: Mapping
    json: Path

    @classmethod
    def of(cls, experiment: str, size: Size, document: Mapping, json: Path) -> "Measurement":
        """The measurement of ``document`` (made read-only) as written to ``json``.

        Parameters
        ----------
        experiment : str
        size : Size
        document : mapping
        json : path-like
        """
        return cls(experiment, size, read_only(document), Path(json))
