"""What a result certifies: a fingerprint of its system, its costs and its constraints.

A certificate (13)/(28) holds for the matrices it was checked on: the same gains and ``V``
on a system with another ``A_i`` (of the same shapes) may let ``V`` rise, and the bound
(14) holds for the stage cost (12) of the synthesis' ``Q_i``, ``R_i`` only. Every result
therefore records a :class:`Fingerprint` of what it certifies, and every consumer that is
handed a result together with a system (or costs) refuses a mismatch with a
:class:`~pwaqr_drake.errors.MismatchError` that names what differs.

The digests are SHA-256 of each array's shape and float64 bytes (``-0.0`` counted as
``0.0``): exact, since a result is meant for the very model it was computed on, or that
model rebuilt by the same code or reloaded from the same file (a YAML or JSON round trip
of a float is exact). They are hex strings, so a fingerprint is stored in a result file's
JSON metadata (:mod:`pwaqr_drake.result_file`).
"""

import hashlib
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..errors import MismatchError, OptionError

__all__ = ["Fingerprint", "check_result", "digest"]

#: The per-mode parts of the system, in the order of :attr:`Fingerprint.modes`.
MODE_PARTS = ("A", "B", "c", "cell H", "cell h")


def digest(*arrays) -> str:
    """The SHA-256 hex digest of the shapes and float64 bytes of ``arrays``, in order.

    Parameters
    ----------
    *arrays : array_like
    """
    hashed = hashlib.sha256()
    for array in arrays:
        # Adding 0.0 turns -0.0 into 0.0: the two are the same model.
        array = np.ascontiguousarray(np.asarray(array, dtype=float) + 0.0)
        hashed.update(repr(array.shape).encode())
        hashed.update(array.tobytes())
    return hashed.hexdigest()


def _cost_digests(pwa, Q, R):
    if Q is None and R is None:
        return None, None
    if Q is None or R is None:
        raise OptionError("give both Q and R, or neither")
    Qs, Rs = pwa.per_mode_costs(Q, R)
    return tuple(digest(q) for q in Qs), tuple(digest(r) for r in Rs)


def _gap_digests(gaps):
    return None if gaps is None else tuple(digest(H, h) for H, h in gaps)


def _pair_digest(pair):
    return None if pair is None else digest(*pair)


def _split(system):
    """``(nominal system, digest of its uncertainty set or None)`` of a
    :class:`~pwaqr_drake.PiecewiseAffineSystem` or an
    :class:`~pwaqr_drake.model.uncertainty.UncertainPWA` (which imports this module)."""
    nominal = getattr(system, "nominal", None)
    return (system, None) if nominal is None else (nominal, system.digest())


@dataclass(frozen=True)
class Fingerprint:
    """What a result certifies: its system, its costs and (where the method has them) its
    constraints, as digests (:func:`digest`).

    Attributes
    ----------
    num_modes, num_states, num_inputs : int
    modes : tuple of tuple of str
        Per mode, the digests of ``A_i``, ``B_i``, ``c_i`` and the cell's ``H_i``, ``h_i``
        (:data:`MODE_PARTS`).
    domain : tuple of str
        The digests of the domain's ``H`` and ``h``.
    Q, R : tuple of str or None
        Per mode, the digests of the validated costs of (12)
        (:meth:`~pwaqr_drake.PiecewiseAffineSystem.per_mode_costs`); None for a result that
        certifies no cost (``"stabilize"``).
    input_bounds, state_constraints : str or None
        The digests of ``(u_min, u_max)`` (``-inf``/``inf`` where unbounded) and of
        ``(G, g)`` the synthesis held on its region; None for a method that takes none.
    gaps : tuple of str or None
        The digest of each gap ``(H, h)`` of the cell cover the synthesis was given; None
        for a method that takes none (it assumes the cells cover the domain).
    uncertainty : str or None
        The digest of the uncertainty set (:class:`~pwaqr_drake.model.uncertainty.UncertainPWA`)
        a robust result certifies; None for a nominal-only result. It is always compared: a
        robust result is refused with the nominal system alone or with another set, and a
        nominal result with any set.
    """

    num_modes: int
    num_states: int
    num_inputs: int
    modes: tuple
    domain: tuple
    Q: tuple | None = None
    R: tuple | None = None
    input_bounds: str | None = None
    state_constraints: str | None = None
    gaps: tuple | None = None
    uncertainty: str | None = None

    @classmethod
    def of(cls, pwa, Q=None, R=None, *, input_bounds=None, state_constraints=None,
           gaps=None) -> "Fingerprint":
        """The fingerprint of ``pwa`` with the costs ``Q``, ``R`` (shared or per mode, as for
        ``per_mode_costs``; both or neither) and the validated constraints ``(u_min, u_max)``,
        ``(G, g)`` and gaps ``((H, h), ...)`` where the method has them. ``pwa`` may be an
        :class:`~pwaqr_drake.model.uncertainty.UncertainPWA`: its nominal system and set.

        Parameters
        ----------
        pwa : PiecewiseAffineSystem or UncertainPWA
        Q, R : array_like or sequence of array_like, optional
        input_bounds, state_constraints : optional
        gaps : sequence of (H, h), optional
        """
        pwa, uncertainty = _split(pwa)
        modes = tuple(
            (digest(a), digest(b), digest(c), digest(cell.A()), digest(cell.b()))
            for a, b, c, cell in zip(pwa.A, pwa.B, pwa.c, pwa.cells))
        Qs, Rs = _cost_digests(pwa, Q, R)
        return cls(num_modes=pwa.num_modes, num_states=pwa.num_states,
                   num_inputs=pwa.num_inputs, modes=modes,
                   domain=(digest(pwa.domain.A()), digest(pwa.domain.b())), Q=Qs, R=Rs,
                   input_bounds=_pair_digest(input_bounds),
                   state_constraints=_pair_digest(state_constraints), gaps=_gap_digests(gaps),
                   uncertainty=uncertainty)

    def check(self, pwa, Q=None, R=None, *, input_bounds=None, state_constraints=None,
              gaps=None, what="the result") -> None:
        """Refuse ``pwa`` (and the costs and constraints given) unless they are the ones
        this fingerprint certifies.

        Parameters
        ----------
        pwa : PiecewiseAffineSystem or UncertainPWA
            With an uncertainty set for a robust result (:attr:`uncertainty`).
        Q, R : optional
            Costs of (12), shared or per mode (both or neither); not compared for a result
            that certifies no cost.
        input_bounds, state_constraints : (array_like, array_like), optional
            Validated ``(u_min, u_max)`` and ``(G, g)``: must be the synthesis' own.
        gaps : sequence of (array_like, array_like), optional
            Validated gaps: must include every gap the synthesis was given (more gaps only
            bound a region further, fewer would drop a part of the domain in no cell).
        what : str
            Names the result in the message.

        Raises
        ------
        MismatchError
            Naming every part that differs (``"mode 1: A differs"``, ``"Q of mode 0
            differs"``, ``"input bounds differ"``), or the sizes (``"the system has 3 modes,
            the result certifies 2"``).
        """
        other = Fingerprint.of(pwa, Q, R, input_bounds=input_bounds,
                               state_constraints=state_constraints, gaps=gaps)
        pwa = _split(pwa)[0]
        sizes = [f"the system has {theirs} {name}, the result certifies {ours}"
                 for name, theirs, ours in (("modes", pwa.num_modes, self.num_modes),
                                            ("states", pwa.num_states, self.num_states),
                                            ("inputs", pwa.num_inputs, self.num_inputs))
                 if theirs != ours]
        if sizes:
            raise MismatchError(f"{what} is for another system: {'; '.join(sizes)}")
        differences = [f"mode {i}: {part} differs"
                       for i, (ours, theirs) in enumerate(zip(self.modes, other.modes))
                       for part, a, b in zip(MODE_PARTS, ours, theirs) if a != b]
        differences += [f"domain {part} differs"
                        for part, a, b in zip(("H", "h"), self.domain, other.domain) if a != b]
        if other.Q is not None and self.Q is not None:
            differences += [f"{name} of mode {i} differs"
                            for name, ours, theirs in (("Q", self.Q, other.Q),
                                                       ("R", self.R, other.R))
                            for i, (a, b) in enumerate(zip(ours, theirs)) if a != b]
        for name, ours, theirs in (("input bounds", self.input_bounds, other.input_bounds),
                                   ("state constraints", self.state_constraints,
                                    other.state_constraints)):
            if theirs is not None and ours != theirs:
                differences.append(f"{name} differ" if ours is not None else
                                   f"{name} differ (the result's method takes none)")
        if other.gaps is not None and self.gaps is not None:
            differences += [f"gap {k} of the synthesis is not among the given gaps"
                            for k, gap in enumerate(self.gaps) if gap not in other.gaps]
        if self.uncertainty != other.uncertainty:
            differences.append(
                "the result is nominal-only, the system carries an uncertainty set"
                if self.uncertainty is None else
                "the result is robust to an uncertainty set, the system given is nominal-only"
                if other.uncertainty is None else "the uncertainty sets differ")
        if differences:
            raise MismatchError(f"{what} certifies other data: {'; '.join(differences)}")

    def to_json(self) -> dict:
        """A dict that ``json.dumps`` writes (tuples become lists), read back by
        :meth:`from_json`."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> "Fingerprint":
        """The fingerprint written by :meth:`to_json`.

        Parameters
        ----------
        data : dict

        Raises
        ------
        ValueError
            ``data`` is not such a dict (the caller names the file).
        """
        def frozen(value):
            return tuple(frozen(v) for v in value) if isinstance(value, list) else value

        def digests(value, count=None):
            return (isinstance(value, tuple) and all(isinstance(v, str) for v in value)
                    and (count is None or len(value) == count))

        names = [f.name for f in fields(cls)]
        if isinstance(data, dict) and "uncertainty" not in data:
            data = {**data, "uncertainty": None}   # written before robust results existed
        if not isinstance(data, dict) or sorted(data) != sorted(names):
            raise ValueError(f"expected a mapping with the keys {', '.join(names)}")
        read = cls(**{key: frozen(value) for key, value in data.items()})
        sizes = (read.num_modes, read.num_states, read.num_inputs)
        if not (all(isinstance(v, int) and not isinstance(v, bool) for v in sizes)
                and isinstance(read.modes, tuple) and len(read.modes) == read.num_modes
                and all(digests(mode, len(MODE_PARTS)) for mode in read.modes)
                and digests(read.domain, 2)
                and all(v is None or digests(v, read.num_modes) for v in (read.Q, read.R))
                and all(v is None or isinstance(v, str)
                        for v in (read.input_bounds, read.state_constraints,
                                  read.uncertainty))
                and (read.gaps is None or digests(read.gaps))):
            raise ValueError("its entries are not the digests of a fingerprint")
        return read

    def __repr__(self) -> str:
        costs = "no cost" if self.Q is None else "Q, R"
        return (f"Fingerprint({self.num_modes} modes, {self.num_states} states, "
                f"{self.num_inputs} inputs, {costs})")


def check_result(result, pwa, Q=None, R=None, *, what="the result", **constraints) -> None:
    """Refuse ``result`` unless its :attr:`fingerprint` certifies ``pwa`` (and ``Q``, ``R``
    and the constraints given, as :meth:`Fingerprint.check`).

    Parameters
    ----------
    result : CertifiedController
        A result of the package (one recording a fingerprint).
    pwa : PiecewiseAffineSystem
    Q, R : array_like or sequence of array_like, optional
    what : str, default 'the result'
        How messages name ``result``.
    **constraints
        As :meth:`Fingerprint.check` takes them.

    Raises
    ------
    MismatchError
        The result records no fingerprint (it is not one of the package's results), or
        it certifies other data.
    """
    fingerprint = getattr(result, "fingerprint", None)
    if not isinstance(fingerprint, Fingerprint):
        raise MismatchError(f"{what} ({type(result).__name__}) records no fingerprint of the "
                            "system and costs it certifies; pass a result of synthesize_pl, "
                            "synthesize_pwa, certify_gains or synthesize_local")
    fingerprint.check(pwa, Q, R, what=what, **constraints)
