"""Argument checks shared by the public entry points: one home for "what was expected".

Every check either returns the value in its canonical type or raises a member of the
:class:`~pwaqr_drake.errors.PwaqrValueError` family naming the argument, what was expected
and what came. Nothing is silently reshaped or converted: a string is never read as a
number, a boolean never as a count, a float never as an integer.
"""

import dataclasses
import numbers

import numpy as np

from .errors import ModelError, OptionError, ShapeError

__all__ = ["as_array", "bound_pair", "flag", "index_pair", "integer", "real", "with_overrides"]


def _is_number(value) -> bool:
    # bool is an int in Python; a flag passed where a number is expected is a mistake.
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def as_array(value, shape, what, *, finite=True) -> np.ndarray:
    """``value`` as a float array of exactly ``shape`` (any shape when ``shape`` is None).

    Parameters
    ----------
    value : object
    shape
    what : str
    finite : bool, default True

    Raises
    ------
    ShapeError
        The value is not numeric (strings, objects, ragged nesting) or its shape differs.
    ModelError
        ``finite`` and an entry is NaN or infinite.
    """
    expected = "numbers" if shape is None else f"numbers in an array of shape {tuple(shape)}"
    try:
        array = np.asarray(value)
    except ValueError as error:  # ragged nesting
        raise ShapeError(f"{what} must be {expected}; {error}") from None
    if array.dtype.kind not in "biuf":
        raise ShapeError(f"{what} must be {expected}; got entries of type {array.dtype}")
    array = array.astype(float)
    if shape is not None and array.shape != tuple(shape):
        raise ShapeError(f"{what} must have shape {tuple(shape)}; got {array.shape}")
    if finite and not np.all(np.isfinite(array)):
        raise ModelError(f"{what} has non-finite entries")
    return array


def real(value, what, *, lower=None, upper=None, strict=False, allow_inf=False) -> float:
    """``value`` as a float, not NaN, finite unless ``allow_inf``, within ``[lower, upper]``
    (``(lower, upper]`` when ``strict``).

    Parameters
    ----------
    value : object
    what : str
    lower, upper : array_like, optional
    strict, allow_inf : bool, default False

    Raises
    ------
    OptionError
        The value is not a real number, is NaN, is infinite without ``allow_inf``, or lies
        outside the bounds.
    """
    expected = "a real number"
    if lower is not None:
        expected += f" {'>' if strict else '>='} {lower}"
    if upper is not None:
        expected += f"{' and' if lower is not None else ''} <= {upper}"
    if not _is_number(value) or np.isnan(value) or (not allow_inf and not np.isfinite(value)):
        raise OptionError(f"{what} must be {'' if allow_inf else 'a finite '}"
                          f"{expected.removeprefix('a ')}; got {value!r}")
    number = float(value)
    below = lower is not None and (number <= lower if strict else number < lower)
    if below or (upper is not None and number > upper):
        raise OptionError(f"{what} must be {expected}; got {value!r}")
    return number


def integer(value, what, *, minimum=None, maximum=None) -> int:
    """``value`` as an int within ``[minimum, maximum]`` (integral numpy types accepted).

    Parameters
    ----------
    value : object
    what : str
    minimum, maximum : optional

    Raises
    ------
    OptionError
        The value is not an integer (a float, a string, a boolean) or lies outside the bounds.
    """
    expected = "an integer" + (f" >= {minimum}" if minimum is not None else "") + (
        f"{' and' if minimum is not None else ''} <= {maximum}" if maximum is not None else "")
    if not isinstance(value, (numbers.Integral,)) or isinstance(value, (bool, np.bool_)):
        raise OptionError(f"{what} must be {expected}; got {value!r}")
    number = int(value)
    if (minimum is not None and number < minimum) or (maximum is not None and number > maximum):
        raise OptionError(f"{what} must be {expected}; got {value!r}")
    return number


def flag(value, what) -> bool:
    """``value`` as a bool (Python or numpy booleans only).

    Parameters
    ----------
    value : object
    what : str

    Raises
    ------
    OptionError
        Anything else, such as the string ``"no"`` (which Python would read as true).
    """
    if not isinstance(value, (bool, np.bool_)):
        raise OptionError(f"{what} must be True or False; got {value!r}")
    return bool(value)


def index_pair(dims, size, what="dims") -> tuple[int, int]:
    """Two distinct indices in ``[0, size)`` (e.g. the state coordinates of a 2-D slice).

    Parameters
    ----------
    dims : sequence of int
    size : int
        The number of coordinates.
    what : str, default 'dims'

    Raises
    ------
    OptionError
        ``dims`` is not two distinct integers in range (naming ``what``).
    """
    try:
        pair = tuple(integer(k, f"{what} entry", minimum=0, maximum=size - 1) for k in dims)
    except TypeError:
        raise OptionError(f"{what} must be two state indices; got {dims!r}") from None
    if len(pair) != 2 or pair[0] == pair[1]:
        raise OptionError(f"{what} must be two distinct state indices in [0, {size - 1}]; got "
                          f"{dims!r}")
    return pair


def bound_pair(bounds, size, name, sides=("lower", "upper")) -> tuple:
    """``bounds = (lower, upper)`` as two float arrays of shape ``(size,)`` with
    ``lower <= upper``; an infinite entry on its own side (``-inf`` below, ``+inf`` above)
    means "unbounded on that side". ``sides`` names the two halves in messages.

    Parameters
    ----------
    bounds : (lower, upper)
    size : int
        The length of each half.
    name : str
    sides : default ('lower', 'upper')

    Raises
    ------
    ShapeError
        Not a pair, or a half that is not numbers of shape ``(size,)``.
    ModelError
        A NaN, ``lower > upper``, ``lower = +inf`` or ``upper = -inf`` (no value satisfies
        those: ``+inf`` is not "no bound").
    """
    if isinstance(bounds, (str, bytes)):
        raise ShapeError(f"{name} must be a pair ({sides[0]}, {sides[1]}); got {bounds!r}")
    try:
        lower, upper = bounds
    except (TypeError, ValueError):
        raise ShapeError(f"{name} must be a pair ({sides[0]}, {sides[1]})") from None
    lower = as_array(lower, (size,), f"{name}: {sides[0]}", finite=False)
    upper = as_array(upper, (size,), f"{name}: {sides[1]}", finite=False)
    for side, value in zip(sides, (lower, upper)):
        if np.any(np.isnan(value)):
            raise ModelError(f"{name}: {side} has NaN entries")
    bad = np.flatnonzero(lower > upper)
    if bad.size:
        raise ModelError(f"{name}: {sides[0]} > {sides[1]} at entries {bad.tolist()}")
    empty = np.flatnonzero((lower == np.inf) | (upper == -np.inf))
    if empty.size:
        raise ModelError(f"{name}: {sides[0]} = +inf or {sides[1]} = -inf at entries "
                         f"{empty.tolist()}: nothing satisfies that (use -inf / +inf for no "
                         "bound)")
    return lower, upper


def with_overrides(kind: type, options, overrides: dict, hint: str = ""):
    """``options``, an instance of the options dataclass ``kind`` (its defaults when None),
    with the keyword ``overrides`` applied and validated by ``kind``; ``hint`` is added to the
    message of an unknown keyword.

    Parameters
    ----------
    kind : type
        An options dataclass.
    options : kind or None
        Its defaults when None.
    overrides : dict
        Field names and values.
    hint : str, default ''

    Raises
    ------
    OptionError
        ``options`` is not a ``kind``, an override names no field of ``kind`` (the message
        names it and the fields), or a value is invalid.
    """
    options = kind() if options is None else options
    if not isinstance(options, kind):
        raise OptionError(f"options must be a {kind.__name__}; got {type(options).__name__}")
    names = [f.name for f in dataclasses.fields(kind)]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise OptionError(f"unknown option(s) {', '.join(map(repr, unknown))} of "
                          f"{kind.__name__}; its fields are {', '.join(names)}"
                          + (f" ({hint})" if hint else ""))
    return dataclasses.replace(options, **overrides) if overrides else options
