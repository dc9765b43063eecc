"""Module-level ``__getattr__`` for names that moved: they keep working for one release."""

import importlib
import warnings


def moved(module_name, targets):
    """A module ``__getattr__`` that resolves each name of ``targets`` (``{name: "module"}``
    or ``{name: "module:new_name"}``) with a ``DeprecationWarning`` naming the new home."""

    def __getattr__(name):
        if name not in targets:
            raise AttributeError(f"module {module_name!r} has no attribute {name!r}")
        where, _, new_name = targets[name].partition(":")
        new_name = new_name or name
        warnings.warn(f"{module_name}.{name} moved to {where}.{new_name}; the old name will "
                      "be removed in the next release", DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(where), new_name)

    return __getattr__
