"""Example systems of the paper and beyond, installed as ``pwaqr_drake.systems``."""
