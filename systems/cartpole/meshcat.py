"""The cart-pole's Meshcat scene around Drake's ``MeshcatVisualizer`` of the plant: the rail
the cart slides on, its two posts, the ground, and a camera that frames them.

The cart (a 0.24 m box centred on the slider joint) runs along the rail at z = 0; the pole
(0.5 m) hangs below the rail when it falls, so the rail stands on posts above the ground.
"""

from pydrake.geometry import Box, Meshcat, Rgba
from pydrake.math import RigidTransform

from pwaqr_drake.drake.meshcat import frame_xz_view

#: The rail's extent along x and the framed heights ``(xmin, xmax, zmin, zmax)`` (m).
VIEW_BOX = (-2.0, 2.0, -0.7, 0.7)
#: Height of the ground's top face (m): below the pole's lowest point (0.55 m under the rail).
GROUND_Z = -0.6
_CART_HALF_HEIGHT = 0.06
_RAIL = Rgba(0.25, 0.25, 0.3, 1.0)
_GROUND = Rgba(0.75, 0.7, 0.6, 1.0)
_RAIL_SIZE = 0.025


def add_track_scene(meshcat: Meshcat) -> None:
    """Ground, rail and posts at ``/cartpole`` on ``meshcat``, and the camera framing
    :data:`VIEW_BOX`.

    Parameters
    ----------
    meshcat : Meshcat
    """
    xmin, xmax, zmin, zmax = VIEW_BOX
    width = xmax - xmin
    centre = 0.5 * (xmin + xmax)
    rail_z = -_CART_HALF_HEIGHT - 0.5 * _RAIL_SIZE
    meshcat.SetObject("/cartpole/rail", Box(width, _RAIL_SIZE, _RAIL_SIZE), _RAIL)
    meshcat.SetTransform("/cartpole/rail", RigidTransform([centre, 0.0, rail_z]))
    post = rail_z - GROUND_Z
    for side, x in (("left", xmin), ("right", xmax)):
        meshcat.SetObject(f"/cartpole/{side}_post", Box(_RAIL_SIZE, _RAIL_SIZE, post), _RAIL)
        meshcat.SetTransform(f"/cartpole/{side}_post",
                             RigidTransform([x, 0.0, GROUND_Z + 0.5 * post]))
    meshcat.SetObject("/cartpole/ground", Box(width + 0.4, 0.6, 0.05), _GROUND)
    meshcat.SetTransform("/cartpole/ground", RigidTransform([centre, 0.0, GROUND_Z - 0.025]))
    frame_xz_view(meshcat, xmin - 0.1, xmax + 0.1, zmin, zmax)
