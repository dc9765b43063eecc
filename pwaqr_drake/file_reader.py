"""Reading system files: the YAML node walker that names file, line and key in every error.

:class:`SystemReader` is shared by :func:`pwaqr_drake.fileio.load_system` (the PWA form) and
:mod:`pwaqr_drake.lcs_file` (the complementarity form); :class:`SystemFile` is what both
return. The forms themselves are described in :mod:`pwaqr_drake.fileio`.
"""

import difflib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pydrake.geometry.optimization import HPolyhedron

from .errors import PwaqrValueError
from .model.polyhedra import box, cell_from_geq, whole_space
from .model.pwa import PiecewiseAffineSystem
from .model.uncertainty import UncertainPWA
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
    contact_law : (ndarray, ndarray) or None
        ``(K, L)`` of a contact-aware law ``u = K x + L lam`` the file records, if any.
    """

    pwa: PiecewiseAffineSystem
    Q: tuple[np.ndarray, ...]
    R: tuple[np.ndarray, ...]
    transitions: tuple[tuple[int, int], ...] | str
    name: str
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    uncertain: UncertainPWA | None = None
    contact_law: tuple | None = None

    def __post_init__(self):
        # A form without names (a complementarity file) gets the default ones.
        if not self.state_names:
            object.__setattr__(self, "state_names",
                               tuple(f"x{i + 1}" for i in range(self.pwa.num_states)))
        if not self.input_names:
            object.__setattr__(self, "input_names",
                               tuple(f"u{i + 1}" for i in range(self.pwa.num_inputs)))

    @property
    def synthesis_transitions(self) -> tuple[tuple[int, int], ...] | None:
        """The ``transitions`` argument for :func:`~pwaqr_drake.synthesize_pl`."""
        return None if self.transitions == "all" else self.transitions


class SystemReader:
    """Walks a composed YAML node tree, reporting errors with file, line and key path
    (:class:`SystemFileError`); shared by :func:`load_system` and
    :mod:`pwaqr_drake.lcs_file`.

    Parameters
    ----------
    path : str or Path
        The system file (YAML or JSON) to read.
    """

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
        """Raise :class:`SystemFileError` naming the file, the line of ``node``, ``where`` and
        ``message``.

        Parameters
        ----------
        node : yaml.Node
            The node whose line is reported.
        where : str
            The key path of the node (e.g. ``"costs.Q"``).
        message : str
        """
        raise SystemFileError(f"{self.path}:{node.start_mark.line + 1}: {where}: {message}")

    def mapping(self, node, where, allowed, required=()):
        """The ``{key: node}`` items of the mapping at ``node``, refusing unknown and missing
        keys.

        Parameters
        ----------
        node : yaml.Node
        where : str
            The key path of the node (``""`` at the top level).
        allowed : sequence of str
            The keys the mapping may have.
        required : sequence of str, default ()
            The keys it must have.
        """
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
        """The list of ``count`` distinct names at ``top[key]``, or ``prefix1..prefixN``.

        Parameters
        ----------
        top : dict
            The top-level mapping's items.
        key : str
        count : int
        prefix : str
            ``"x"`` for states, ``"u"`` for inputs.
        """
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
        and column and the line it is on.

        Parameters
        ----------
        node : yaml.Node
        where : str
            The key path of the node.
        shape : tuple of int or None
        """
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
        """The non-empty list of rows of length ``columns`` at ``node``, as an array.

        Parameters
        ----------
        node : yaml.Node
        where : str
            The key path of the node.
        columns : int
            The length of each row.
        """
        if not isinstance(node, yaml.SequenceNode) or not node.value:
            self.fail(node, where, f"expected a non-empty list of rows of length {columns} "
                                   "(or an empty list with an empty right-hand side for the "
                                   "whole space)")
        return self.array(node, where, (len(node.value), columns))

    def polyhedron(self, node, where, n):
        """The ``HPolyhedron`` in ``R^n`` given at ``node``.

        Parameters
        ----------
        node : yaml.Node
            A mapping with ``H``/``h``, ``E``/``e`` (``E x >= e``) or ``lower``/``upper``.
        where : str
            The key path of the node.
        n : int
            The dimension of the space.
        """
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


    def costs(self, node, n, m):
        """The shared ``(Q, R)`` of a ``costs`` mapping.

        Parameters
        ----------
        node : yaml.Node
        n, m : int
            The numbers of states and inputs.
        """
        costs = self.mapping(node, "costs", ("Q", "R"), required=("Q", "R"))
        return (self.array(costs["Q"], "costs.Q", (n, n)),
                self.array(costs["R"], "costs.R", (m, m)))

    def transitions(self, top):
        """The ``transitions`` entry: ``"all"`` (also when omitted), ``"reachable"`` or pairs.

        Parameters
        ----------
        top : dict
            The top-level ``{key: node}`` items (:meth:`mapping`).
        """
        if "transitions" not in top:
            return "all"
        node = top["transitions"]
        value = yaml.safe_load(yaml.serialize(node))
        if value in ("all", "reachable"):
            return value
        if isinstance(value, list) and all(
                isinstance(p, list) and len(p) == 2 and all(isinstance(k, int) for k in p)
                for p in value):
            return tuple((int(i), int(j)) for i, j in value)
        self.fail(node, "transitions", "expected 'all', 'reachable' or a list of [i, j]")

    def system_file(self, top, pwa, Q, R, transitions, **extra):
        """The :class:`SystemFile` of a built model, its costs and transitions checked
        against it (errors re-raised with the file name).

        Parameters
        ----------
        top : dict
            The top-level ``{key: node}`` items (:meth:`mapping`); its ``name`` is read.
        pwa : PiecewiseAffineSystem
        Q, R : ndarray or Sequence[ndarray]
            Shared or per-mode (:meth:`PiecewiseAffineSystem.per_mode_costs`).
        transitions : str or tuple of (i, j)
            As from :meth:`transitions`.
        **extra
            Further fields of :class:`SystemFile`.
        """
        try:
            Q, R = pwa.per_mode_costs(Q, R)
            if isinstance(transitions, tuple):
                transitions = pwa.check_transitions(transitions)
        except PwaqrValueError as error:
            raise SystemFileError(f"{self.path}: {error}") from None
        name = str(yaml.safe_load(yaml.serialize(top["name"]))) if "name" in top else self.path.stem
        return SystemFile(pwa=pwa, Q=Q, R=R, transitions=transitions, name=name, **extra)
