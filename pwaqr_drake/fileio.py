"""System files (YAML or JSON): :func:`load_system`, :func:`save_system`, and the checks of
file paths that the command line and :mod:`pwaqr_drake.result_file` share.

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
    states: [p, v]              # optional names of the n states (figures), default x1..xn
    inputs: [u]                 # optional names of the m inputs, default u1..um
    uncertainty:                # optional: the models and disturbances of a robust design
      modes:                    # per mode, its vertex models (A, B, c as above)
        - - {A: [[...]], B: [[...]], c: [...]}
          - {A: [[...]], B: [[...]]}
      disturbance:              # optional: E w with w in a polytope
        E: [[...]]              # n x q
        vertices: [[...]]       # N x q ... or lower: / upper: (q each, a box)

Every problem is reported as a :class:`SystemFileError` naming the file, the line and the
key path (``modes[1].A``), and what was expected: a bad number by its row and column (or
its entry in a vector), counted from 0 like the modes; an unknown key with the closest valid
one. A file that cannot be read or written raises :class:`FileAccessError`.

A polyhedron with no inequalities (the whole space, e.g. the 4-cell system's domain) is
written ``H: []`` and ``h: []``: :func:`save_system` writes it so and :func:`load_system`
reads it back as the whole space.

Saved synthesis results (npz + JSON metadata) are :mod:`pwaqr_drake.result_file`.
"""

import difflib
import json
import re
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pydrake.geometry.optimization import HPolyhedron

from .errors import MismatchError, PwaqrValueError
from .model.polyhedra import box, cell_from_geq, whole_space
from .model.pwa import PiecewiseAffineSystem
from .model.uncertainty import DisturbanceSet, UncertainPWA
from .records import CompactRepr


class SystemFileError(PwaqrValueError):
    """A system or result file is malformed; the message names the file, line and key."""


class FileAccessError(SystemFileError):
    """A file cannot be read or written (missing, a folder, no permission); the command
    line's exit status 3."""


def check_readable(path: str | Path, what: str = "file") -> Path:
    """``path`` as a :class:`~pathlib.Path` once it opens for reading.

    Parameters
    ----------
    path : str or Path
    what : str, default 'file'

    Raises
    ------
    FileAccessError
        Missing, a folder, or not readable.
    """
    path = Path(path)
    try:
        with open(path, "rb"):
            pass
    except OSError as error:
        raise FileAccessError(f"{path}: cannot read the {what}: {error.strerror}") from None
    return path


def check_writable(path: str | Path, what: str = "file") -> Path:
    """``path`` once a file can be written there; its folder must exist (it is not created,
    so that a mistyped folder is not silently made). Nothing is left behind.

    Parameters
    ----------
    path : str or Path
    what : str, default 'file'

    Raises
    ------
    FileAccessError
        The folder is missing, the path is a folder, or it is not writable.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise FileAccessError(f"{path}: cannot write the {what}: the folder {path.parent} "
                              "does not exist")
    existed = path.exists()
    try:
        # Appending nothing to an existing file leaves it as it is.
        with open(path, "ab"):
            pass
    except OSError as error:
        raise FileAccessError(f"{path}: cannot write the {what}: {error.strerror}") from None
    if not existed:
        path.unlink()
    return path


def check_writable_folder(path: str | Path, what: str = "folder") -> Path:
    """``path`` once it is a folder where files can be written, created (with its parents)
    if missing.

    Parameters
    ----------
    path : str or Path
    what : str, default 'folder'

    Raises
    ------
    FileAccessError
        It cannot be created (a file in the way, no permission) or is not writable.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        raise FileAccessError(f"{path}: cannot write the {what}: {error.strerror}") from None
    return path


def _shape_text(shape):
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + \
        ("," if len(shape) == 1 else "") + ")"


def _nested_shape(node):
    """The shape of a rectangular nest of YAML sequences (``()`` for a scalar), or None."""
    if not isinstance(node, yaml.SequenceNode):
        return ()
    shapes = {_nested_shape(child) for child in node.value}
    if len(shapes) > 1 or None in shapes:
        return None
    return (len(node.value),) + (shapes.pop() if shapes else ())


def _entry(index):
    """Words for where an entry sits: ``entry 2`` of a vector, ``row 1, column 0`` of a matrix."""
    return f"entry {index[0]}" if len(index) == 1 else f"row {index[0]}, column {index[1]}"


#: A number written with a decimal comma (``0,9``).
_DECIMAL_COMMA = re.compile(r"[-+]?\d+,\d+")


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
    state_names, input_names : tuple of str
        The file's ``states`` and ``inputs`` (``x1..xn`` and ``u1..um`` when omitted).
    uncertain : UncertainPWA or None
        ``pwa`` with the file's uncertainty set (the argument of a robust synthesis); None
        when the file has none.
    """

    pwa: PiecewiseAffineSystem
    Q: tuple[np.ndarray, ...]
    R: tuple[np.ndarray, ...]
    transitions: tuple[tuple[int, int], ...] | str
    name: str
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    uncertain: UncertainPWA | None = None

    @property
    def synthesis_transitions(self) -> tuple[tuple[int, int], ...] | None:
        """The ``transitions`` argument for :func:`~pwaqr_drake.synthesize_pl`."""
        return None if self.transitions == "all" else self.transitions


class _Reader:
    """Walks a composed YAML node tree, reporting errors with file, line and key path."""

    def __init__(self, path):
        self.path = check_readable(path, "system file")
        self.constructor = yaml.constructor.SafeConstructor()   # YAML's own scalar types
        try:
            self.root = yaml.compose(self.path.read_text())
        except UnicodeDecodeError:
            raise SystemFileError(f"{self.path}: not a text (YAML/JSON) file") from None
        except yaml.YAMLError as error:
            mark = getattr(error, "problem_mark", None)
            line = f":{mark.line + 1}" if mark is not None else ""
            raise SystemFileError(f"{self.path}{line}: not valid YAML/JSON: "
                                  f"{getattr(error, 'problem', error)}") from None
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
                guess = difflib.get_close_matches(str(key.value), allowed, n=1)
                hint = f"did you mean '{guess[0]}'? " if guess else ""
                self.fail(key, f"{where}.{key.value}" if where else key.value,
                          f"unknown key; {hint}allowed: {', '.join(allowed)}")
            items[key.value] = value
        for key in required:
            if key not in items:
                self.fail(node, where or "top level", f"missing key '{key}'")
        return items

    def names(self, top, key, count, prefix):
        """The list of ``count`` distinct names at ``top[key]``, or ``prefix1..prefixN``."""
        if key not in top:
            return tuple(f"{prefix}{i + 1}" for i in range(count))
        node = top[key]
        value = yaml.safe_load(yaml.serialize(node))
        if (not isinstance(value, list) or len(value) != count
                or not all(isinstance(v, str) and v for v in value) or len(set(value)) != count):
            self.fail(node, key, f"expected a list of {count} distinct names (one per "
                                 f"{'state' if prefix == 'x' else 'input'}), got {value!r}")
        return tuple(value)

    def array(self, node, where, shape):
        """The array at ``node``: first its nesting against ``shape`` (None: any positive
        length), naming the row that is too short or long, then each entry, naming its row
        and column and the line it is on."""
        actual = _nested_shape(node)
        if actual is None:
            self._ragged(node, where, shape)
        if len(actual) != len(shape) or any(e is not None and e != a or a == 0
                                            for e, a in zip(shape, actual)):
            if isinstance(node, yaml.ScalarNode):
                got = repr(node.value)
            elif isinstance(node, yaml.MappingNode):
                got = "a mapping"
            elif len(actual) == 1 and len(shape) == 2:
                got = f"a flat list of {actual[0]} entries; write each row as a list"
                width = shape[1] or 1
                if actual[0] % width == 0:
                    texts = [child.value for child in node.value]
                    got += ", e.g. [" + ", ".join(
                        "[" + ", ".join(texts[k:k + width]) + "]"
                        for k in range(0, len(texts), width)) + "]"
            else:
                got = _shape_text(actual)
            self.fail(node, where, f"expected shape {_shape_text(shape)}, got {got}")
        array = np.empty(actual)
        for index in np.ndindex(*actual):
            entry = node
            for k in index:
                entry = entry.value[k]
            array[index] = self._number(entry, where, index)
        return array

    def _ragged(self, node, where, shape):
        """Fail at the first row whose length differs from the expected one (or the first
        row's); a row that is too long may hold a decimal comma, ``0,9`` reads as 0 and 9."""
        if len(shape) == 1:
            i = next(i for i, child in enumerate(node.value) if _nested_shape(child) != ())
            self.fail(node.value[i], where, f"entry {i}: expected a number, got a list")
        width = shape[1] if len(shape) == 2 and shape[1] is not None else None
        for i, row in enumerate(node.value):
            if not isinstance(row, yaml.SequenceNode):
                self.fail(row, where, f"row {i} is not a list (expected shape "
                                      f"{_shape_text(shape)})")
            width = len(row.value) if width is None else width
            if len(row.value) != width:
                count = len(row.value)
                hint = (" (a decimal comma, if any, splits a number in two: write 0.9, "
                        "not 0,9)" if count > width else "")
                self.fail(row, where, f"row {i} has {count} entr{'y' if count == 1 else 'ies'}"
                                      f", expected {width}{hint}")
        self.fail(node, where, f"expected shape {_shape_text(shape)}: rows of numbers")

    def _number(self, node, where, index):
        """A finite float from one scalar entry."""
        value = (self.constructor.construct_object(node) if isinstance(node, yaml.ScalarNode)
                 else None)
        if isinstance(value, str):
            try:
                # YAML 1.1 reads 1e-3 (no point) as text; Python's float reads it as a number.
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            text = node.value if isinstance(node, yaml.ScalarNode) else "a nested list or mapping"
            hint = (" (decimals are written with a point: 0.9)"
                    if isinstance(value, str) and _DECIMAL_COMMA.fullmatch(value) else "")
            self.fail(node, where, f"{_entry(index)}: {text!r} is not a number{hint}")
        try:
            number = float(value)
        except OverflowError:   # an integer beyond the floats
            number = np.inf
        if not np.isfinite(number):
            self.fail(node, where, f"{_entry(index)}: {node.value!r}: entries must be finite")
        return number

    def rows(self, node, where, columns):
        if not isinstance(node, yaml.SequenceNode) or not node.value:
            self.fail(node, where, f"expected a non-empty list of rows of length {columns} "
                                   "(or an empty list with an empty right-hand side for the "
                                   "whole space)")
        return self.array(node, where, (len(node.value), columns))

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
                if all(isinstance(items[key], yaml.SequenceNode) and not items[key].value
                       for key in (first, second)):
                    # No inequalities: the whole space, as save_system writes it.
                    return whole_space(n)
                M = self.rows(items[first], f"{where}.{first}", n)
                v = self.array(items[second], f"{where}.{second}", (M.shape[0],))
                return HPolyhedron(M, v) if first == "H" else cell_from_geq(M, v)
        self.fail(node, where, "give H/h, E/e or lower/upper")


def load_system(path: str | Path) -> SystemFile:
    """Read a system file (module docstring) and return a :class:`SystemFile`.

    Parameters
    ----------
    path : str or Path

    Raises
    ------
    SystemFileError
        Naming the file, line and key of the first problem; model errors of
        :class:`~pwaqr_drake.PiecewiseAffineSystem` are re-raised with the file name.
    """
    reader = _Reader(path)
    top = reader.mapping(reader.root, "", ("name", "modes", "domain", "costs", "transitions",
                                           "states", "inputs", "uncertainty"),
                         required=("modes",))
    modes_node = top["modes"]
    if not isinstance(modes_node, yaml.SequenceNode) or not modes_node.value:
        reader.fail(modes_node, "modes", "expected a non-empty list of modes")
    first = reader.mapping(modes_node.value[0], "modes[0]", ("A", "B", "c", "cell", "Q", "R"),
                           required=("A", "B"))
    # The first mode fixes n and m; every matrix (this one's too) is then checked against them.
    rows = first["A"].value if isinstance(first["A"], yaml.SequenceNode) else ()
    n = reader.array(first["A"], "modes[0].A", (len(rows) or None,) * 2).shape[0]
    m = reader.array(first["B"], "modes[0].B", (n, None)).shape[1]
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
    uncertain = (_uncertainty(reader, top["uncertainty"], pwa) if "uncertainty" in top
                 else None)
    return SystemFile(pwa=pwa, Q=Q, R=R, transitions=transitions, name=name,
                      state_names=reader.names(top, "states", n, "x"),
                      input_names=reader.names(top, "inputs", m, "u"), uncertain=uncertain)


def _uncertainty(reader: _Reader, node, pwa: PiecewiseAffineSystem) -> UncertainPWA:
    """The ``uncertainty`` section (module docstring) of a file whose system is ``pwa``."""
    n, m = pwa.num_states, pwa.num_inputs
    items = reader.mapping(node, "uncertainty", ("modes", "disturbance"), required=("modes",))
    modes = items["modes"]
    if not isinstance(modes, yaml.SequenceNode) or len(modes.value) != pwa.num_modes:
        reader.fail(modes, "uncertainty.modes", f"expected a list of the vertex models of each "
                                                f"of the {pwa.num_modes} modes")
    vertices = []
    for i, mode in enumerate(modes.value):
        where = f"uncertainty.modes[{i}]"
        if not isinstance(mode, yaml.SequenceNode) or not mode.value:
            reader.fail(mode, where, "expected a non-empty list of models {A, B, c}")
        models = []
        for v, model in enumerate(mode.value):
            at = f"{where}[{v}]"
            parts = reader.mapping(model, at, ("A", "B", "c"), required=("A", "B"))
            models.append((reader.array(parts["A"], f"{at}.A", (n, n)),
                           reader.array(parts["B"], f"{at}.B", (n, m)),
                           reader.array(parts["c"], f"{at}.c", (n,)) if "c" in parts
                           else np.zeros(n)))
        vertices.append(models)
    disturbance = None
    if "disturbance" in items:
        where = "uncertainty.disturbance"
        parts = reader.mapping(items["disturbance"], where, ("E", "vertices", "lower", "upper"),
                               required=("E",))
        E = reader.array(parts["E"], f"{where}.E", (n, None))
        q = E.shape[1]
        if ("vertices" in parts) == ("lower" in parts or "upper" in parts):
            reader.fail(items["disturbance"], where, "give vertices, or lower and upper")
        if "vertices" in parts:
            corners = reader.array(parts["vertices"], f"{where}.vertices", (None, q))
        else:
            if "lower" not in parts or "upper" not in parts:
                reader.fail(items["disturbance"], where, "give both 'lower' and 'upper'")
            lower = reader.array(parts["lower"], f"{where}.lower", (q,))
            upper = reader.array(parts["upper"], f"{where}.upper", (q,))
        try:
            disturbance = (DisturbanceSet(corners, E) if "vertices" in parts
                           else DisturbanceSet.box(lower, upper, E))
        except PwaqrValueError as error:
            reader.fail(items["disturbance"], where, str(error))
    return UncertainPWA(pwa, tuple(vertices), disturbance)


def _polyhedron_dict(polyhedron):
    return {"H": polyhedron.A().tolist(), "h": polyhedron.b().tolist()}


def save_system(path: str | Path, pwa: PiecewiseAffineSystem,
                Q: np.ndarray | Sequence[np.ndarray], R: np.ndarray | Sequence[np.ndarray],
                transitions: Sequence[tuple[int, int]] | str = "all",
                name: str | None = None, uncertain: UncertainPWA | None = None) -> None:
    """Write ``pwa`` and its costs as a system file; YAML, or JSON for a ``.json`` path.

    With ``uncertain`` (whose nominal system is ``pwa``) its vertex models and disturbance
    are written as the ``uncertainty`` section, which :func:`load_system` reads back into
    :attr:`SystemFile.uncertain`.

    ``Q`` and ``R`` are shared or per-mode (:meth:`PiecewiseAffineSystem.per_mode_costs`); a
    cell or domain with no inequalities is written ``H: []``, ``h: []`` (the whole space),
    which :func:`load_system` reads back.

    Parameters
    ----------
    path : str or Path
    pwa : PiecewiseAffineSystem
    Q, R : ndarray or Sequence[ndarray]
    transitions : Sequence[tuple[int, int]] or str, default 'all'
    name : str, optional
    """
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
    if uncertain is not None:
        if uncertain.nominal is not pwa:
            raise MismatchError("uncertain must be the uncertainty set of pwa (its nominal "
                                "system)")
        section = {"modes": [[{"A": A.tolist(), "B": B.tolist(), "c": c.tolist()}
                              for A, B, c in mode] for mode in uncertain.vertices]}
        if uncertain.disturbance is not None:
            section["disturbance"] = {"E": uncertain.disturbance.matrix.tolist(),
                                      "vertices": uncertain.disturbance.vertices.tolist()}
        document["uncertainty"] = section
    path = Path(path)
    text = (json.dumps(document, indent=2) if path.suffix == ".json"
            else yaml.safe_dump(document, sort_keys=False))
    path.write_text(text)
