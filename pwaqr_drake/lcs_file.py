"""System files in the complementarity form: a linear complementarity system (LCS).

:func:`pwaqr_drake.load_system` reads a file whose top level has the key ``lcs`` with this
module; the form (YAML or JSON, errors with file, line and key as for the PWA form)::

    lcs:
      A: [[...], ...]           # n x n
      B: [[...], ...]           # n x k
      D: [[...], ...]           # n x m (the contact forces lam enter the dynamics)
      E: [[...], ...]           # m x n
      F: [[...], ...]           # m x m, a P-matrix
      c: [...]                  # optional (m), zero when omitted
      d: [...]                  # optional (n), zero when omitted
      H: [[...]]                # optional (m x k), must be zero (docs/limitations.md)
      time_step: 0.01           # optional: the LCS is continuous, discretized with this step
      discretization: zoh       # optional: zoh (default) or euler
    domain:                     # required: H/h, E/e or lower/upper, bounded
      lower: [...]
      upper: [...]
    costs: {Q: [[...]], R: [[...]]}   # required
    law:                        # optional: a contact-aware law u = K x + L lam
      K: [[...]]                # k x n
      L: [[...]]                # k x m
    transitions: all            # optional, as in the PWA form (indices of the modes found)
    name: my system             # optional

The model is :meth:`pwaqr_drake.PiecewiseAffineSystem.from_lcs` (its ``lcs`` gives the contact
forces of each mode); the returned :class:`~pwaqr_drake.file_reader.SystemFile` carries the law
(``contact_law``).
"""

import yaml

from .errors import PwaqrValueError
from .file_reader import SystemFile, SystemFileError, SystemReader
from .model.pwa import PiecewiseAffineSystem

__all__ = ["read_lcs"]

_KEYS = ("A", "B", "D", "E", "F", "c", "d", "H", "time_step", "discretization")


def _scalar(reader, node, where, kinds, expected):
    value = yaml.safe_load(yaml.serialize(node))
    if kinds == (int, float) and isinstance(value, str):
        try:
            value = float(value)    # YAML 1.1 reads 1e-3 (no point) as text
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, kinds):
        reader.fail(node, where, f"expected {expected}, got {node.value!r}" if
                    isinstance(node, yaml.ScalarNode) else f"expected {expected}")
    return value


def read_lcs(reader: SystemReader) -> SystemFile:
    """The :class:`SystemFile` of the LCS file read by ``reader`` (module docstring).

    Parameters
    ----------
    reader : SystemReader

    Raises
    ------
    SystemFileError
        Naming the file, line and key; errors of the model (``H != 0``, a ``F``
        that is not a P-matrix, ...) are re-raised with the file name.
    """
    top = reader.mapping(reader.root, "", ("name", "lcs", "domain", "costs", "law",
                                           "transitions"), required=("lcs", "domain", "costs"))
    items = reader.mapping(top["lcs"], "lcs", _KEYS, required=("A", "B", "D", "E", "F"))
    rows = items["A"].value if isinstance(items["A"], yaml.SequenceNode) else ()
    n = reader.array(items["A"], "lcs.A", (len(rows) or None,) * 2).shape[0]
    B = reader.array(items["B"], "lcs.B", (n, None))
    D = reader.array(items["D"], "lcs.D", (n, None))
    k, m = B.shape[1], D.shape[1]
    shapes = {"A": (n, n), "E": (m, n), "F": (m, m), "c": (m,), "d": (n,), "H": (m, k)}
    data = {key: reader.array(items[key], f"lcs.{key}", shape)
            for key, shape in shapes.items() if key in items}
    time_step = (_scalar(reader, items["time_step"], "lcs.time_step", (int, float), "a number")
                 if "time_step" in items else None)
    discretization = (_scalar(reader, items["discretization"], "lcs.discretization", str,
                              "zoh or euler") if "discretization" in items else "zoh")
    domain = reader.polyhedron(top["domain"], "domain", n)
    Q, R = reader.costs(top["costs"], n, k)
    law = None
    if "law" in top:
        gains = reader.mapping(top["law"], "law", ("K", "L"), required=("K", "L"))
        law = (reader.array(gains["K"], "law.K", (k, n)), reader.array(gains["L"], "law.L", (k, m)))
    transitions = reader.transitions(top)
    try:
        pwa = PiecewiseAffineSystem.from_lcs(
            data["A"], B, D, data["E"], data["F"], data.get("c"), data.get("d"), data.get("H"),
            domain=domain, time_step=time_step, discretization=discretization)
    except PwaqrValueError as error:
        raise SystemFileError(f"{reader.path}: {error}") from None
    return reader.system_file(top, pwa, Q, R, transitions, contact_law=law)
