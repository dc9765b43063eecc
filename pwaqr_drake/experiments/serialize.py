"""Experiment results as JSON: frozen dataclasses, arrays, enums and paths to plain values."""

import dataclasses
import enum
import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np


def to_json(value):
    """``value`` with every dataclass, array, enum (its value), path, tuple and mapping made
    JSON-ready.

    Non-finite floats become None (JSON has no inf or nan); dataclass fields marked
    ``metadata={"json": False}`` (large logs, solver objects) are left out.

    Parameters
    ----------
    value : object
        A result, or any value inside one.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.metadata.get("json", True)}
    if isinstance(value, Mapping):
        return {str(key): to_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(item) for item in value]
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, np.generic):
        return to_json(value.item())
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, enum.Enum):
        return to_json(value.value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path, value) -> Path:
    """Write :func:`to_json` of ``value`` to ``path`` (parents created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_json(value), indent=1))
    return path
