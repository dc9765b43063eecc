"""Saved synthesis results: :func:`save_result` and :func:`load_result` (npz + JSON metadata).

``numpy.savez`` of ``K_i``, ``P_i``, ``W_i``, ``Y_i`` (per mode ``i``) and ``metadata``, a
JSON text with the package, Drake and numpy versions, the method, the solver report, the
certificate summary, the transition set, ``gamma``, ``success`` and the result's
fingerprint (:mod:`pwaqr_drake.model.fingerprint`): the saved law and bound are handed out only
for the system (and costs) it certifies. A file written before fingerprints were stored is
refused for use (synthesize it again); its metadata still loads.
"""

import json
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from importlib.metadata import version
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import OutsideDomainError
from .fileio import SystemFileError, check_readable, check_writable
from .model.control import PiecewiseAffineControlLaw
from .model.fingerprint import Fingerprint
from .model.pwa import PiecewiseAffineSystem
from .model.quadratic import PiecewiseQuadratic
from .records import CompactRepr

if TYPE_CHECKING:
    from .synthesis.pl import PLSynthesisResult

@dataclass(frozen=True, eq=False, repr=False)
class SavedResult(CompactRepr):
    """A synthesis result read back by :func:`load_result`.

    Attributes
    ----------
    K, P, W, Y : tuple of ndarray
    metadata : dict
        Versions, method, solver report, certificate summary, transitions, gamma, success.
    fingerprint : Fingerprint or None
        What the result certifies; None in a file written before fingerprints were stored.
    """

    K: tuple
    P: tuple
    W: tuple
    Y: tuple
    metadata: dict
    fingerprint: Fingerprint | None = None

    def check(self, pwa: PiecewiseAffineSystem,
              Q: np.ndarray | Sequence[np.ndarray] | None = None,
              R: np.ndarray | Sequence[np.ndarray] | None = None) -> None:
        """Refuse ``pwa`` (and ``Q``, ``R`` when given) unless the saved result certifies them.

        Raises
        ------
        MismatchError
            Naming what differs (:meth:`~pwaqr_drake.model.fingerprint.Fingerprint.check`).
        SystemFileError
            The file records no fingerprint (written by an older version).
        """
        if self.fingerprint is None:
            raise SystemFileError(
                f"the saved result (pwaqr-drake {self.metadata.get('pwaqr_drake')}) records no "
                "fingerprint of the system and costs it certifies; synthesize it again")
        self.fingerprint.check(pwa, Q, R, what="the saved result")

    def control_law(self, pwa: PiecewiseAffineSystem) -> PiecewiseAffineControlLaw:
        """The saved gains as a :class:`~pwaqr_drake.PiecewiseAffineControlLaw` on ``pwa``,
        which must be the system the result certifies (:meth:`check`)."""
        if not self.metadata.get("success"):
            raise SystemFileError(
                f"the saved {self.metadata.get('method')} result is not certified: "
                f"{self.metadata.get('message')}")
        self.check(pwa)
        return PiecewiseAffineControlLaw(pwa, self.K)

    def cost_bound(self, pwa: PiecewiseAffineSystem, x0: np.ndarray) -> float:
        """``x0' P_{i(0)} x0`` (Lemma 1/2) with the saved ``P``, on the system the result
        certifies (:meth:`check`); a bound on the cost (12) with the synthesis' ``Q``, ``R``,
        from the states of the saved certified region (``OutsideDomainError`` elsewhere)."""
        self.check(pwa)
        x0 = np.asarray(x0, dtype=float)
        value = PiecewiseQuadratic.lyapunov(self.P).value(x0, pwa.mode_of(x0))
        region = self.metadata.get("region")
        if region and region["rho"] is not None and not (
                value <= region["rho"] if region["closed"] else value < region["rho"]):
            raise OutsideDomainError(f"x0 = {x0.tolist()} lies outside the certified region "
                                     f"(V(x0) = {value:.6g}, rho = {region['rho']:.6g}): the "
                                     "cost bound holds only from its states")
        return value


def save_result(path: str | Path, result: "PLSynthesisResult") -> None:
    """Write a :class:`~pwaqr_drake.PLSynthesisResult` as npz + JSON metadata.

    Raises
    ------
    FileAccessError
        ``path`` cannot be written (its folder is missing, or it is a folder).
    """
    check_writable(path, "result file")
    metadata = {
        "pwaqr_drake": version("pwaqr-drake"), "drake": version("drake"),
        "numpy": np.__version__, "method": result.method, "success": result.success,
        "message": result.message, "gamma": result.gamma, "margin": result.margin,
        "transitions": [list(pair) for pair in result.transitions],
        "report": asdict(result.report),
        "certificate": None if result.certificate is None else {
            "passed": result.certificate.passed,
            "worst_pair_margin": result.certificate.worst_pair_margin,
            "worst_sample": result.certificate.worst_sample,
            "tolerance": result.certificate.tolerance,
            "failures": list(result.certificate.failures)},
        "fingerprint": None if result.fingerprint is None else result.fingerprint.to_json(),
        # The certified region {V < rho} (or <=): enough to refuse a bound from outside it.
        "region": None if result.region is None else {
            "rho": float(result.region.rho) if np.isfinite(result.region.rho) else None,
            "closed": bool(result.region.closed)},
    }
    arrays = {f"{name}_{i}": value for name in ("K", "P", "W", "Y")
              for i, value in enumerate(getattr(result, name))}
    with open(path, "wb") as handle:
        np.savez(handle, metadata=json.dumps(metadata), **arrays)


def load_result(path: str | Path) -> SavedResult:
    """Read a result written by :func:`save_result`.

    Raises
    ------
    SystemFileError
        The file is not such a result (:class:`FileAccessError`: it cannot be read).
    """
    path = check_readable(path, "result file")
    try:
        with np.load(path, allow_pickle=False) as data:
            metadata = json.loads(str(data["metadata"]))
            count = sum(1 for key in data.files if key.startswith("K_"))
            arrays = {name: tuple(data[f"{name}_{i}"] for i in range(count))
                      for name in ("K", "P", "W", "Y")}
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as error:
        raise SystemFileError(f"{path}: not a pwaqr-drake result file ({error})") from None
    stored = metadata.get("fingerprint")
    try:
        fingerprint = None if stored is None else Fingerprint.from_json(stored)
    except ValueError as error:
        raise SystemFileError(f"{path}: the result's fingerprint is malformed ({error})") from None
    return SavedResult(metadata=metadata, fingerprint=fingerprint, **arrays)
