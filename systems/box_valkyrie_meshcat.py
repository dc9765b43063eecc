"""Deprecated: the box Valkyrie's Meshcat code is :mod:`pwaqr_drake.systems.box_valkyrie.meshcat`
(and :func:`pwaqr_drake.experiments.box_valkyrie.record_push`); these names keep working for
one release."""

from ._deprecation import moved

_MESHCAT = "pwaqr_drake.systems.box_valkyrie.meshcat"
__getattr__ = moved(__name__, {
    "BODY_SIZE": _MESHCAT, "LIMB_RADIUS": _MESHCAT, "FORCE_SCALE": _MESHCAT,
    "BoxValkyrieVisualizer": _MESHCAT, "add_static_scene": _MESHCAT,
    "save_pose_sequence": _MESHCAT, "record_push": "pwaqr_drake.experiments.box_valkyrie"})
