"""Drake's cart-pole between two soft walls, and its LCS read off the ``MultibodyPlant``.

The plant is ``cart_pole.sdf`` with a collision sphere at the pole's point mass and two
frictionless walls (boxes welded to the world) at :data:`WALL_GAP` on either side of the upright
tip, simulated with Drake's compliant point contact (force ``k * penetration``, no dissipation).
:func:`lcs_from_plant` builds the linear complementarity model of Aydinoglu et al. from the plant
itself: ``A, B`` by ``Linearize`` about the upright, and for each wall the signed distance
``phi_k`` to the tip and its Jacobian ``J_k`` from SceneGraph's distance query and the plant's
kinematics, the stiffness ``k`` from the geometries' proximity properties (combined as Drake
combines two point-contact stiffnesses, ``k1 k2 / (k1 + k2)``). With ``x`` the deviation from
the upright, the contact force ``lam_k >= 0`` is complementary to
``phi_k(0) + J_k q + lam_k / k >= 0`` (``E = [J, 0]``, ``F = I / k``, ``c = phi(0)``), and
enters as ``D = [0; M^-1 J']``.
"""

from pathlib import Path

import numpy as np
from pydrake.geometry import (AddContactMaterial, Box, Meshcat, ProximityProperties,
                              SceneGraph, Sphere)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (AddMultibodyPlantSceneGraph, ContactModel, CoulombFriction,
                                     MultibodyPlant)
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Linearize

from pwaqr_drake.drake.closed_loop import ClosedLoop, build_closed_loop
from pwaqr_drake.drake.meshcat import offline_meshcat, record_to_html
from pwaqr_drake.drake.systems import PiecewiseLinearController
from pwaqr_drake.model.control import PiecewiseAffineControlLaw

from .meshcat import add_track_scene
from .plant import SDF_URL, UPRIGHT_INPUT, UPRIGHT_STATE, make_plant, upright_operating_point

__all__ = ["TIP_RADIUS", "TIP_STIFFNESS", "WALL_GAP", "WALL_STIFFNESS", "add_walled_plant",
           "build_walled_closed_loop", "lcs_from_plant", "record_walled_html"]

#: The collision sphere at the pole's point mass (the radius of its visual sphere).
TIP_RADIUS = 0.05
#: Free distance between the upright tip and each wall.
WALL_GAP = 0.1
#: Point-contact stiffness of the tip and of the walls (N/m): soft walls, ``k / m_pole`` of
#: the order of the peer's cart-pole (10 N/m on 0.1 kg).
TIP_STIFFNESS = 200.0
WALL_STIFFNESS = 200.0
_WALL_SIZE = (0.1, 0.5, 1.0)


def _properties(stiffness):
    properties = ProximityProperties()
    AddContactMaterial(dissipation=0.0, point_stiffness=stiffness,
                       friction=CoulombFriction(0.0, 0.0), properties=properties)
    return properties


def add_walled_plant(builder: DiagramBuilder) -> tuple[MultibodyPlant, SceneGraph]:
    """Add the continuous cart-pole with its tip sphere and two walls (point contact) to
    ``builder``; returns the finalized plant and its SceneGraph.

    Parameters
    ----------
    builder : DiagramBuilder
    """
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    Parser(plant).AddModelsFromUrl(SDF_URL)
    pole = plant.GetBodyByName("Pole")
    plant.RegisterCollisionGeometry(pole, RigidTransform(), Sphere(TIP_RADIUS), "tip",
                                    _properties(TIP_STIFFNESS))
    tip_height = 0.5   # the joint is 0.5 m above the point mass, which is upright above it
    for side in (-1.0, 1.0):
        centre = side * (WALL_GAP + TIP_RADIUS + _WALL_SIZE[0] / 2)
        pose = RigidTransform([centre, 0.0, tip_height])
        plant.RegisterCollisionGeometry(plant.world_body(), pose, Box(*_WALL_SIZE),
                                        f"wall{int(side)}", _properties(WALL_STIFFNESS))
        plant.RegisterVisualGeometry(plant.world_body(), pose, Box(*_WALL_SIZE),
                                     f"wall{int(side)}_visual", np.array([0.6, 0.6, 0.7, 0.6]))
    plant.set_contact_model(ContactModel.kPoint)
    plant.Finalize()
    return plant, scene_graph


def _stiffness(inspector, geometry):
    return inspector.GetProximityProperties(geometry).GetProperty("material",
                                                                  "point_contact_stiffness")


def lcs_from_plant() -> dict:
    """The LCS of the walled cart-pole about the upright, from the plant (module docstring).

    Returns
    -------
    dict
        ``A, B, D, E, F, c`` of the continuous LCS in deviations from the upright (state
        ``[x, theta - pi, xdot, thetadot]``), for :meth:`PiecewiseAffineSystem.from_lcs`.
    """
    builder = DiagramBuilder()
    plant, scene_graph = add_walled_plant(builder)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositionsAndVelocities(plant_context, UPRIGHT_STATE)
    # The free dynamics about the upright (no contact there: the walls are WALL_GAP away),
    # linearized on the same SDF without the geometry port (Linearize needs every input fixed
    # in AutoDiff, which a SceneGraph query is not).
    free = make_plant()
    free_context = free.CreateDefaultContext()
    free.SetPositionsAndVelocities(free_context, UPRIGHT_STATE)
    free.get_actuation_input_port().FixValue(free_context, UPRIGHT_INPUT)
    linear = Linearize(free, free_context,
                       input_port_index=free.get_actuation_input_port().get_index(),
                       output_port_index=free.get_state_output_port().get_index())
    query = plant.get_geometry_query_input_port().Eval(plant_context)
    inspector = query.inspector()
    tip_frame = plant.GetBodyByName("Pole").body_frame()
    mass = plant.CalcMassMatrix(plant_context)
    nq = plant.num_positions()
    rows, gaps, stiffness = [], [], []
    for pair in sorted(query.ComputeSignedDistancePairwiseClosestPoints(),
                       key=lambda p: inspector.GetName(p.id_A) + inspector.GetName(p.id_B)):
        names = (inspector.GetName(pair.id_A), inspector.GetName(pair.id_B))
        if not any(name.endswith("tip") for name in names):
            continue
        tip_is_a = names[0].endswith("tip")
        # The witness point on the tip, in the tip's frame, and the normal pointing from the
        # wall to the tip: d(phi)/dq = n' J_tip.
        witness = pair.p_ACa if tip_is_a else pair.p_BCb
        normal = pair.nhat_BA_W if tip_is_a else -pair.nhat_BA_W
        frame_pose = inspector.GetPoseInFrame(pair.id_A if tip_is_a else pair.id_B)
        jacobian = plant.CalcJacobianTranslationalVelocity(
            plant_context, JacobianWrtVariable.kV, tip_frame, frame_pose @ witness,
            plant.world_frame(), plant.world_frame())
        rows.append(normal @ jacobian)
        gaps.append(pair.distance)
        k1, k2 = _stiffness(inspector, pair.id_A), _stiffness(inspector, pair.id_B)
        stiffness.append(k1 * k2 / (k1 + k2))
    J = np.array(rows)
    m = len(rows)
    return dict(A=linear.A(), B=linear.B(), D=np.vstack([np.zeros((nq, m)),
                                                        np.linalg.solve(mass, J.T)]),
                E=np.hstack([J, np.zeros((m, nq))]), F=np.diag(1.0 / np.array(stiffness)),
                c=np.array(gaps))


def build_walled_closed_loop(law: PiecewiseAffineControlLaw, time_step: float,
                             meshcat: Meshcat | None = None) -> ClosedLoop:
    """The walled cart-pole driven by ``u = K_i (x - x*) + b_i`` through a zero-order hold of
    period ``time_step``; ``law`` is on the model of :func:`lcs_from_plant`.

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
    time_step : float
        The hold period (s).
    meshcat : Meshcat, optional
        Visualizes the run; None: no visualization.
    """
    builder = DiagramBuilder()
    plant, scene_graph = add_walled_plant(builder)
    controller = PiecewiseLinearController(law, upright_operating_point())
    return build_closed_loop(plant, controller, time_step, builder=builder,
                             scene_graph=scene_graph, meshcat=meshcat)


def record_walled_html(law: PiecewiseAffineControlLaw, time_step: float, angle: float,
                       path: str | Path, duration: float = 4.0) -> Path:
    """Run ``law`` on the walled plant from rest at pole angle ``angle`` (rad from upright) in
    Meshcat and write the recording as standalone HTML
    (:func:`~pwaqr_drake.drake.meshcat.record_to_html`).

    Parameters
    ----------
    law : PiecewiseAffineControlLaw
        A law on the model of :func:`lcs_from_plant`.
    time_step : float
        The hold period (s).
    angle : float
        The initial pole angle from the upright (rad); the cart starts centred.
    path : str or Path
        The HTML file to write.
    duration : float, default 4.0
        Simulated seconds.
    """
    meshcat = offline_meshcat()
    add_track_scene(meshcat)
    closed_loop = build_walled_closed_loop(law, time_step, meshcat=meshcat)
    simulator = Simulator(closed_loop.diagram)
    closed_loop.set_initial_state(simulator.get_mutable_context(),
                                  UPRIGHT_STATE + np.array([0.0, angle, 0.0, 0.0]))

    def run():
        simulator.Initialize()
        simulator.AdvanceTo(duration)

    caption = (f"cart-pole between soft walls (Drake compliant contact): pole {angle:+.3f} rad "
               f"from upright, the certified SDP2* law through a {time_step * 1e3:g} ms hold")
    return record_to_html(meshcat, run, path, caption=caption)
