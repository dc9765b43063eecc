"""The linear complementarity benchmarks of Aydinoglu, Preciado & Posa (T-RO 2021) as system
files of the complementarity form; :mod:`.benchmarks` loads them (provenance in docs/lcs.md)."""

from .benchmarks import NAMES, load, path

__all__ = ["NAMES", "load", "path"]
