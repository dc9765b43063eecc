"""A compact ``repr`` for the package's frozen result dataclasses.

Results hold arrays, tuples of per-mode matrices and nested results; the dataclass default
``repr`` prints every matrix and the default ``==`` raises on arrays. Result classes are
declared ``@dataclass(frozen=True, eq=False, repr=False)`` (identity equality) and inherit
:class:`CompactRepr`, whose ``repr`` names each field with its type and shape only.
"""

import dataclasses

import numpy as np


def _summary(value) -> str:
    if isinstance(value, np.ndarray):
        return f"array{value.shape}"
    if isinstance(value, (tuple, list)):
        if value and all(isinstance(v, np.ndarray) for v in value):
            return f"({len(value)} arrays of shape {value[0].shape})"
        if len(value) <= 4 and all(isinstance(v, (int, float, str, bool)) for v in value):
            return repr(tuple(value))
        return f"({len(value)} items)"
    if isinstance(value, dict):
        return f"{{{len(value)} entries}}"
    if dataclasses.is_dataclass(value) or hasattr(value, "__dict__"):
        return f"{type(value).__name__}(...)"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class CompactRepr:
    """Mixin: ``ClassName(field=<short summary>, ...)`` without array contents."""

    def __repr__(self) -> str:
        fields = ", ".join(f"{f.name}={_summary(getattr(self, f.name))}"
                           for f in dataclasses.fields(self) if f.repr)
        return f"{type(self).__name__}({fields})"

