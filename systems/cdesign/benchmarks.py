"""The linear complementarity benchmarks of Aydinoglu, Preciado & Posa (T-RO 2021), transcribed
from the published ``controller.mat`` files of github.com/AlpAydinoglu/cdesign into system files
of the complementarity form (:mod:`pwaqr_drake.lcs_file`); provenance in docs/lcs.md."""

from pathlib import Path

from pwaqr_drake.errors import OptionError
from pwaqr_drake.fileio import load_system

__all__ = ["NAMES", "load", "path"]

#: The benchmarks, by file name.
NAMES = ("cartpole", "partial_feedback", "high_dimensional")


def path(name: str) -> Path:
    """The system file of benchmark ``name`` (one of :data:`NAMES`).

    Parameters
    ----------
    name : str
    """
    if name not in NAMES:
        raise OptionError(f"unknown cdesign benchmark {name!r}; expected one of {NAMES}")
    return Path(__file__).with_name(f"{name}.yaml")


def load(name: str):
    """:func:`pwaqr_drake.load_system` of benchmark ``name``.

    Parameters
    ----------
    name : str
        One of :data:`NAMES`.
    """
    return load_system(path(name))
