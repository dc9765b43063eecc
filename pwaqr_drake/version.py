"""The package's version (the base floor: :mod:`pwaqr_drake.reproduce` writes it into its
report without importing the front door)."""

__version__ = "0.1.0"
