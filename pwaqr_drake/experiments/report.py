"""One reported quantity of an experiment, beside the paper's value (``rows(result)``)."""

from dataclasses import dataclass


@dataclass(frozen=True)
class Row:
    """One reported quantity.

    Attributes
    ----------
    experiment : str
    quantity : str
    ours : float or str
    paper : float, str or None
        The paper's value, None where the paper gives none.
    note : str
    size : str
        Which size of the experiment produced ``ours`` (``"quick"`` or ``"full"``; set by
        :func:`pwaqr_drake.reproduce.reproduce`, empty elsewhere).
    """

    experiment: str
    quantity: str
    ours: object
    paper: object = None
    note: str = ""
    size: str = ""
