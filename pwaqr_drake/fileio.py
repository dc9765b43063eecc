"""System files (YAML or JSON) and saved synthesis results (npz + JSON metadata).

System file
-----------
A mapping with these keys (JSON is read as YAML, so both formats give line numbers in
errors)::

    modes:                      # one entry per mode, in order
      - A: [[...], ...]         # n x n
        B: [[...], ...]         # n x m
        c: [...]                # optional affine term (n), zero when omitted
        cell:                   # optional for a single mode (then the whole space)
          H: [[...], ...]       # H x <= h ...
          h: [...]
          # ... or E: / e: for the paper's E x >= e
        Q: [[...]]              # optional per-mode cost, overrides costs.Q
        R: [[...]]
    domain:                     # optional: H/h, E/e, or lower/upper (a box)
      lower: [...]
      upper: [...]
    costs:                      # required unless every mode gives Q and R
      Q: [[...]]
      R: [[...]]
    transitions: all            # optional: all (default), reachable, or [[i, j], ...]
    name: my system             # optional

Every problem is reported as a :class:`SystemFileError` naming the file, the line and the
key path (``modes[1].A``), and what was expected.

Result file
-----------
``numpy.savez`` of ``K_i``, ``P_i``, ``W_i``, ``Y_i`` (per mode ``i``) and ``metadata``, a
JSON text with the package, Drake and numpy versions, the method, the solver report, the
certificate summary, the transition set, ``gamma``, ``success`` and the result's
fingerprint (:mod:`pwaqr_drake.fingerprint`): the saved law and bound are handed out only
for the system (and costs) it certifies. A file written before fingerprints were stored is
refused for use (synthesize it again); its metadata still loads.
"""

import json
from dataclasses import asdict, dataclass
from importlib.metadata import version
from pathlib import Path

import numpy as np
import yaml
from pydrake.geometry.optimization import HPolyhedron

from .control import PiecewiseAffineControlLaw
from .errors import PwaqrValueError
from .fingerprint import Fingerprint
from .polyhedra import box, cell_from_geq
from .pwa import PiecewiseAffineSystem
from .records import CompactRepr


class SystemFileError(PwaqrValueError):
    """A system or result file is malformed; the message names the file, line and key."""


@dataclass(frozen=True, eq=False, repr=False)
class SystemFile(CompactRepr):
    """What a system file describes.

    Attributes
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : tuple of ndarray
        Per-mode cost matrices (validated by ``pwa.per_mode_costs``).
    transitions : tuple of (int, int) or str
        Pairs, or ``"all"`` / ``"reachable"``.
    name : str
    """

    pwa: PiecewiseAffineSystem
    Q: tuple
    R: tuple
    transitions: tuple | str
    name: str

    @property
    def synthesis_transitions(self) -> tuple | None:
        """The ``transitions`` argument for :func:`~pwaqr_drake.synthesize_pl`."""
        return None if self.transitions == "all" else self.transitions


class _Reader:
    """Walks a composed YAML node tree, reporting errors with file, line and key path."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self.root = yaml.compose(self.path.read_text())
        except yaml.YAMLError as error:
            mark = getattr(error, "problem_mark", None)
            line = f":{mark.line + 1}" if mark is not None else ""
            raise SystemFileError(f"{self.path}{line}: not valid YAML/JSON: "
                                  f"{getattr(error, 'problem', error)}") from None
        except OSError as error:
            raise SystemFileError(f"{self.path}: cannot read: {error.strerror}") from None
        if self.root is None:
            raise SystemFileError(f"{self.path}: the file is empty")

    def fail(self, node, where, message):
        raise SystemFileError(f"{self.path}:{node.start_mark.line + 1}: {where}: {message}")

    def mapping(self, node, where, allowed, required=()):
        if not isinstance(node, yaml.MappingNode):
            self.fail(node, where, "expected a mapping")
        items = {}
        for key, value in node.value:
            if key.value not in allowed:
                self.fail(key, f"{where}.{key.value}" if where else key.value,
                          f"unknown key; allowed: {', '.join(allowed)}")
            items[key.value] = value
        for key in required:
            if key not in items:
                self.fail(node, where or "top level", f"missing key '{key}'")
        return items

    def array(self, node, where, shape):
        value = yaml.safe_load(yaml.serialize(node))
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(node, where, f"expected numbers in an array of shape {shape}")
        if array.shape != tuple(shape):
            self.fail(node, where, f"expected shape {tuple(shape)}, got {array.shape}")
        if not np.all(np.isfinite(array)):
            self.fail(node, where, "entries must be finite")
        return array

    def rows(self, node, where, columns):
        value = yaml.safe_load(yaml.serialize(node))
        if not isinstance(value, list) or not value:
            self.fail(node, where, f"expected a non-empty list of rows of length {columns}")
        return self.array(node, where, (len(value), columns))

    def polyhedron(self, node, where, n):
        items = self.mapping(node, where, ("H", "h", "E", "e", "lower", "upper"))
        for first, second in (("H", "h"), ("E", "e"), ("lower", "upper")):
            if first in items or second in items:
                if first not in items or second not in items:
                    self.fail(node, where, f"give both '{first}' and '{second}'")
                if len(items) != 2:
                    self.fail(node, where, "give exactly one of H/h, E/e or lower/upper")
                if first == "lower":
                    return box(self.array(items["lower"], f"{where}.lower", (n,)),
                               self.array(items["upper"], f"{where}.upper", (n,)))
                M = self.rows(items[first], f"{where}.{first}", n)
                v = self.array(items[second], f"{where}.{second}", (M.shape[0],))
                return HPolyhedron(M, v) if first == "H" else cell_from_geq(M, v)
        self.fail(node, where, "give H/h, E/e or lower/upper")


def load_system(path) -> SystemFile:
    """Read a system file (module docstring) and return a :class:`SystemFile`.

    Raises
    ------
    SystemFileError
        Naming the file, line and key of the first problem; model errors of
        :class:`~pwaqr_drake.PiecewiseAffineSystem` are re-raised with the file name.
    """
    reader = _Reader(path)
    top = reader.mapping(reader.root, "", ("name", "modes", "domain", "costs", "transitions"),
                         required=("modes",))
    modes_node = top["modes"]
    if not isinstance(modes_node, yaml.SequenceNode) or not modes_node.value:
        reader.fail(modes_node, "modes", "expected a non-empty list of modes")
    first = reader.mapping(modes_node.value[0], "modes[0]", ("A", "B", "c", "cell", "Q", "R"),
                           required=("A", "B"))
    A0 = yaml.safe_load(yaml.serialize(first["A"]))
    n = len(A0) if isinstance(A0, list) else 0
    B0 = yaml.safe_load(yaml.serialize(first["B"]))
    m = len(B0[0]) if isinstance(B0, list) and B0 and isinstance(B0[0], list) else 0
    if n == 0 or m == 0:
        reader.fail(modes_node.value[0], "modes[0]", "A must be an n x n and B an n x m list of rows")
    A, B, c, cells, Q, R = [], [], [], [], [], []
    for i, node in enumerate(modes_node.value):
        where = f"modes[{i}]"
        items = reader.mapping(node, where, ("A", "B", "c", "cell", "Q", "R"),
                               required=("A", "B"))
        A.append(reader.array(items["A"], f"{where}.A", (n, n)))
        B.append(reader.array(items["B"], f"{where}.B", (n, m)))
        c.append(reader.array(items["c"], f"{where}.c", (n,)) if "c" in items else np.zeros(n))
        if "cell" in items:
            cells.append(reader.polyhedron(items["cell"], f"{where}.cell", n))
        elif len(modes_node.value) > 1:
            reader.fail(node, where, "missing key 'cell' (needed when there are several modes)")
        Q.append(reader.array(items["Q"], f"{where}.Q", (n, n)) if "Q" in items else None)
        R.append(reader.array(items["R"], f"{where}.R", (m, m)) if "R" in items else None)
    if any(q is None for q in Q) or any(r is None for r in R):
        if "costs" not in top:
            reader.fail(reader.root, "costs", "missing: give costs.Q and costs.R, or Q and R in "
                                              "every mode")
        costs = reader.mapping(top["costs"], "costs", ("Q", "R"), required=("Q", "R"))
        shared_Q = reader.array(costs["Q"], "costs.Q", (n, n))
        shared_R = reader.array(costs["R"], "costs.R", (m, m))
        Q = [shared_Q if q is None else q for q in Q]
        R = [shared_R if r is None else r for r in R]
    domain = reader.polyhedron(top["domain"], "domain", n) if "domain" in top else None
    transitions = "all"
    if "transitions" in top:
        node = top["transitions"]
        value = yaml.safe_load(yaml.serialize(node))
        if value in ("all", "reachable"):
            transitions = value
        elif isinstance(value, list) and all(
                isinstance(p, list) and len(p) == 2 and all(isinstance(k, int) for k in p)
                for p in value):
            transitions = tuple((int(i), int(j)) for i, j in value)
        else:
            reader.fail(node, "transitions", "expected 'all', 'reachable' or a list of [i, j]")
    try:
        pwa = PiecewiseAffineSystem(A, B, c, cells=cells or None, domain=domain)
        Q, R = pwa.per_mode_costs(Q, R)
        if isinstance(transitions, tuple):
            transitions = pwa.check_transitions(transitions)
    except PwaqrValueError as error:
        raise SystemFileError(f"{reader.path}: {error}") from None
    name = str(yaml.safe_load(yaml.serialize(top["name"]))) if "name" in top else reader.path.stem
    return SystemFile(pwa=pwa, Q=Q, R=R, transitions=transitions, name=name)


def _polyhedron_dict(polyhedron):
    return {"H": polyhedron.A().tolist(), "h": polyhedron.b().tolist()}


def save_system(path, pwa: PiecewiseAffineSystem, Q, R, transitions: tuple | str = "all",
                name: str | None = None) -> None:
    """Write ``pwa`` and its costs as a system file; YAML, or JSON for a ``.json`` path."""
    Q, R = pwa.per_mode_costs(Q, R)
    modes = []
    for i in range(pwa.num_modes):
        mode = {"A": pwa.A[i].tolist(), "B": pwa.B[i].tolist(), "c": pwa.c[i].tolist(),
                "cell": _polyhedron_dict(pwa.cells[i]), "Q": Q[i].tolist(), "R": R[i].tolist()}
        modes.append(mode)
    document = {"name": name or Path(path).stem, "modes": modes,
                "domain": _polyhedron_dict(pwa.domain),
                "transitions": transitions if isinstance(transitions, str)
                else [list(pair) for pair in transitions]}
    path = Path(path)
    text = (json.dumps(document, indent=2) if path.suffix == ".json"
            else yaml.safe_dump(document, sort_keys=False))
    path.write_text(text)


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

    def check(self, pwa: PiecewiseAffineSystem, Q=None, R=None) -> None:
        """Refuse ``pwa`` (and ``Q``, ``R`` when given) unless the saved result certifies them.

        Raises
        ------
        MismatchError
            Naming what differs (:meth:`~pwaqr_drake.fingerprint.Fingerprint.check`).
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

    def cost_bound(self, pwa: PiecewiseAffineSystem, x0) -> float:
        """``x0' P_{i(0)} x0`` (Lemma 1/2) with the saved ``P``, on the system the result
        certifies (:meth:`check`); a bound on the cost (12) with the synthesis' ``Q``, ``R``."""
        self.check(pwa)
        x0 = np.asarray(x0, dtype=float)
        return float(x0 @ self.P[pwa.mode_of(x0)] @ x0)


def save_result(path, result) -> None:
    """Write a :class:`~pwaqr_drake.PLSynthesisResult` as npz + JSON metadata."""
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
    }
    arrays = {f"{name}_{i}": value for name in ("K", "P", "W", "Y")
              for i, value in enumerate(getattr(result, name))}
    with open(path, "wb") as handle:
        np.savez(handle, metadata=json.dumps(metadata), **arrays)


def load_result(path) -> SavedResult:
    """Read a result written by :func:`save_result`.

    Raises
    ------
    SystemFileError
        The file is not such a result.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            metadata = json.loads(str(data["metadata"]))
            count = sum(1 for key in data.files if key.startswith("K_"))
            arrays = {name: tuple(data[f"{name}_{i}"] for i in range(count))
                      for name in ("K", "P", "W", "Y")}
    except (OSError, KeyError, ValueError) as error:
        raise SystemFileError(f"{path}: not a pwaqr-drake result file ({error})") from None
    stored = metadata.get("fingerprint")
    try:
        fingerprint = None if stored is None else Fingerprint.from_json(stored)
    except ValueError as error:
        raise SystemFileError(f"{path}: the result's fingerprint is malformed ({error})") from None
    return SavedResult(metadata=metadata, fingerprint=fingerprint, **arrays)
