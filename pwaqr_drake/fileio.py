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

A file with the key ``lcs`` instead of ``modes`` is a linear complementarity system, read by
:mod:`pwaqr_drake.lcs_file` (its docstring gives the form).

Every problem is reported as a :class:`SystemFileError` naming the file, the line and the
key path (``modes[1].A``), and what was expected: a bad number by its row and column (or
its entry in a vector), counted from 0 like the modes; an unknown key with the closest valid
one. A file that cannot be read or written raises :class:`FileAccessError`.

A polyhedron with no inequalities (the whole space, e.g. the 4-cell system's domain) is
written ``H: []`` and ``h: []``: :func:`save_system` writes it so and :func:`load_system`
reads it back as the whole space.

Saved synthesis results (npz + JSON metadata) are :mod:`pwaqr_drake.result_file`.
"""

import json
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from .errors import MismatchError, PwaqrValueError
from .file_reader import (FileAccessError, SystemFile, SystemFileError, SystemReader,
                          check_readable)
from .lcs_file import read_lcs
from .model.pwa import PiecewiseAffineSystem
from .model.uncertainty import DisturbanceSet, UncertainPWA

__all__ = ["FileAccessError", "SystemFile", "SystemFileError", "check_readable",
           "check_writable", "check_writable_folder", "load_system", "save_system"]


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
    reader = SystemReader(path)
    if isinstance(reader.root, yaml.MappingNode) and any(key.value == "lcs"
                                                         for key, _ in reader.root.value):
        return read_lcs(reader)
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
        shared_Q, shared_R = reader.costs(top["costs"], n, m)
        Q = [shared_Q if q is None else q for q in Q]
        R = [shared_R if r is None else r for r in R]
    domain = reader.polyhedron(top["domain"], "domain", n) if "domain" in top else None
    transitions = reader.transitions(top)
    try:
        pwa = PiecewiseAffineSystem(A, B, c, cells=cells or None, domain=domain)
    except PwaqrValueError as error:
        raise SystemFileError(f"{reader.path}: {error}") from None
    uncertain = (_uncertainty(reader, top["uncertainty"], pwa) if "uncertainty" in top
                 else None)
    return reader.system_file(top, pwa, Q, R, transitions,
                              state_names=reader.names(top, "states", n, "x"),
                              input_names=reader.names(top, "inputs", m, "u"),
                              uncertain=uncertain)


def _uncertainty(reader: SystemReader, node, pwa: PiecewiseAffineSystem) -> UncertainPWA:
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
    uncertain : UncertainPWA, optional
        An uncertainty set whose nominal system is ``pwa``.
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
