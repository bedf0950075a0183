"""The simulated world: the Cartesian probing robot and hydroelastic compliant organs.

Frames: W, the world, is the robot frame R of the paper; C is the organ's
CAD frame, posed in W by X_WC (the inverse of the registration X_CR the
estimator looks for); B is the probe ball's centre, the tool's origin.
"""

import os
from dataclasses import dataclass, field

import numpy as np
import trimesh
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Mesh,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import PdControllerGains

from models.features import blob_mesh, prism_mesh, tube_mesh
from models.tetmesh import check_closed, compliant_mesh_files

MODELS_DIR = os.path.dirname(os.path.abspath(__file__))
PROBE_URL = "package://palpation/cartesian_probe.sdf"
ROBOT_JOINTS = ("x", "y", "z")

# Friction 0: the paper lubricated (silicone) or hydrated (liver) the surface,
# and any friction pushes a sphere sliding in a pressure field off its normal.
_FRICTIONLESS = CoulombFriction(static_friction=0.0, dynamic_friction=0.0)


def _contact_properties(dissipation):
    props = ProximityProperties()
    AddContactMaterial(dissipation=dissipation, friction=_FRICTIONLESS, properties=props)
    return props


def AddCartesianProbe(plant, probe_radius, resolution_hint=1e-3, dissipation=1.0, kp=2e6, kd=2e4):
    """Add the Cartesian robot of ``cartesian_probe.sdf`` with its probe ball.

    Args:
        plant: A MultibodyPlant, not finalized.
        probe_radius: Radius of the rigid probe ball, m.
        resolution_hint: Tessellation of the ball's rigid hydroelastic
            surface, m (1 mm reads 1% low at 3 mm depth, 2 mm 5% low). The
            facets lie inside the sphere, so the ball first feels the tissue
            late by up to their sag, by an amount that depends on the
            direction: on planes up to 0.024 mm at 1 mm, 0.06 mm at 2 mm
            (tests/test_world.py).
        dissipation: Hunt-Crossley dissipation of the ball, s/m.
        kp, kd: Gains of the plant's built-in PD on each axis (N/m, N s/m),
            stable at h = 1 ms with p = 2e6.

    Returns:
        The robot's ModelInstanceIndex.
    """
    parser = Parser(plant)
    parser.package_map().Add("palpation", MODELS_DIR)
    (instance,) = parser.AddModels(url=PROBE_URL)
    tool = plant.GetBodyByName("tool", instance)
    props = _contact_properties(dissipation)
    AddRigidHydroelasticProperties(resolution_hint=resolution_hint, properties=props)
    plant.RegisterCollisionGeometry(
        tool, RigidTransform(), Sphere(probe_radius), "probe_ball", props
    )
    plant.RegisterVisualGeometry(
        tool,
        RigidTransform(),
        Sphere(probe_radius),
        "probe_ball_visual",
        np.array([0.85, 0.85, 0.9, 1.0]),
    )
    for name in ROBOT_JOINTS:
        actuator = plant.GetJointActuatorByName(name, instance)
        actuator.set_controller_gains(PdControllerGains(p=kp, d=kd))
    return instance


@dataclass
class TissueGeometry:
    """What ``AddTissue`` put in the plant.

    Attributes:
        name: The organ's geometry name.
        mesh_C: The organ surface in its frame C, m.
        X_WC: The organ's pose in the world (robot) frame.
        modulus: Hydroelastic modulus of the base tissue, Pa.
        features: (name, mesh in C, modulus) of each stiff feature.
        files: The cached .vtk / .obj files, by geometry name.
    """

    name: str
    mesh_C: trimesh.Trimesh
    X_WC: RigidTransform
    modulus: float
    features: list = field(default_factory=list)
    files: dict = field(default_factory=dict)


def feature_mesh(organ_C, feature):
    """The closed surface of a ``StiffFeature`` in the organ frame."""
    if feature.kind == "blob":
        return blob_mesh(organ_C, feature.center_xy_m, feature.semi_axes_m, feature.burial_depth_m)
    if feature.kind == "tube":
        return tube_mesh(organ_C, feature.path_xy_m, feature.radius_m, feature.burial_depth_m)
    if feature.kind == "prism":
        return prism_mesh(
            organ_C, feature.polygon_xy_m, feature.thickness_m, feature.burial_depth_m
        )
    raise ValueError(f"feature kind {feature.kind!r}: use blob, tube or prism")


def AddTissue(
    plant,
    mesh_C,
    X_WC,
    modulus,
    features=(),
    dissipation=1.0,
    max_tet_volume=2e-8,
    name="organ",
    resolution_hint=2e-3,
    mesher="ftetwild",
    feature_meshes=None,
):
    """Add an organ as compliant hydroelastic tissue anchored to the world.

    The organ is tetrahedralized (cached by content); each stiff feature is
    its own compliant geometry overlapping it. Drake gives every geometry
    the pressure field E * dist / H (zero on its whole boundary); the forces
    on the probe from the organ and the features add.

    Args:
        plant: A MultibodyPlant, not finalized.
        mesh_C: Closed organ surface (trimesh) in its frame C, m.
        X_WC: The organ's pose in the world.
        modulus: Base tissue hydroelastic modulus E, Pa.
        features: ``StiffFeature`` objects (see models.scenarios).
        dissipation: Hunt-Crossley dissipation, s/m.
        max_tet_volume: Largest tetrahedron of the tissue mesh, m^3.
        mesher: The tetrahedralizer, "ftetwild" or "tetgen" (models.tetmesh).
        name: Geometry name of the organ.
        resolution_hint: Ignored by Drake for a .vtk; kept for primitives.
        feature_meshes: The features' surfaces in C, if already made (e.g. by
            ``check_scenario_geometry``); else made here.

    Returns:
        TissueGeometry.
    """
    check_closed(mesh_C, name)
    tissue = TissueGeometry(name, mesh_C, X_WC, modulus)
    world = plant.world_body()
    parts = [(name, mesh_C, modulus, max_tet_volume)]
    if feature_meshes is None:
        feature_meshes = [feature_mesh(mesh_C, f) for f in features]
    for i, (feature, fmesh) in enumerate(zip(features, feature_meshes, strict=True)):
        fname = f"{name}_feature{i}_{feature.kind}"
        tissue.features.append((fname, fmesh, feature.modulus_Pa))
        parts.append((fname, fmesh, feature.modulus_Pa, min(max_tet_volume, fmesh.volume / 20)))
    for pname, pmesh, E, vol in parts:
        files = compliant_mesh_files(pmesh, vol, name=pname, mesher=mesher)
        tissue.files[pname] = files
        props = _contact_properties(dissipation)
        AddCompliantHydroelasticProperties(
            resolution_hint=resolution_hint, hydroelastic_modulus=E, properties=props
        )
        plant.RegisterCollisionGeometry(world, X_WC, Mesh(files["vtk"]), pname, props)
    plant.RegisterVisualGeometry(
        world,
        X_WC,
        Mesh(tissue.files[name]["obj"]),
        f"{name}_visual",
        np.array([0.93, 0.62, 0.55, 1.0]),
    )
    return tissue


def populate_world(plant, scenario, organ_C=None):
    """Add a scenario's robot and tissue to a plant (not finalized).

    Args:
        plant: The MultibodyPlant.
        scenario: A ``models.scenarios.Scenario``.
        organ_C: The organ mesh in C, if already made (else from the scenario).

    Returns:
        (robot model instance, TissueGeometry).
    """
    from models.scenarios import X_WC, organ_mesh

    p = scenario.probe
    o = scenario.organ
    mesh = organ_mesh(scenario) if organ_C is None else organ_C
    feature_meshes = check_scenario_geometry(scenario, mesh)
    robot = AddCartesianProbe(
        plant, p.radius_m, p.resolution_hint_m, o.dissipation_s_per_m, p.kp_N_per_m, p.kd_N_s_per_m
    )
    tissue = AddTissue(
        plant,
        mesh,
        RigidTransform(X_WC(scenario)),
        o.base_modulus_Pa,
        o.features,
        o.dissipation_s_per_m,
        o.max_tet_volume_m3,
        feature_meshes=feature_meshes,
        mesher=o.mesher,
    )
    return robot, tissue


def check_scenario_geometry(scenario, mesh_C):
    """Check that the organ is closed, the features inside it, the ROI over it.

    Returns:
        The features' surfaces in the organ frame (made to check them).

    Raises:
        ScenarioError: naming the field at fault.
    """
    from models.features import FeatureError, top_surface
    from models.scenarios import X_WC, ScenarioError
    from models.tetmesh import TetMeshError
    from systems.estimation.domain import RegionOfInterest

    try:
        check_closed(mesh_C, "organ")
    except TetMeshError as err:
        raise ScenarioError(f"organ: {err}") from None
    meshes = []
    for i, feature in enumerate(scenario.organ.features):
        name = f"organ.features[{i}]"
        try:
            fmesh = feature_mesh(mesh_C, feature)
        except FeatureError as err:
            raise ScenarioError(f"{name}: {err}") from None
        outside = ~mesh_C.contains(fmesh.vertices)
        if outside.any():
            raise ScenarioError(
                f"{name} ({feature.kind}): {outside.sum()} of {len(outside)} of its surface "
                "points are outside the organ; make it smaller or bury it less deep"
            )
        meshes.append(fmesh)
    if scenario.pose_seed is not None:
        # A pose drawn from a distribution may leave part of the ROI off the
        # organ: those probes find no tissue, as they would on a real robot.
        return meshes
    mesh_W = mesh_C.copy().apply_transform(X_WC(scenario))
    roi = RegionOfInterest(scenario.roi_xy_m)
    try:
        top_surface(mesh_W, np.vstack([roi.vertices, roi.grid(n=15)]), "roi_xy_m")
    except FeatureError as err:
        raise ScenarioError(
            f"{err} (the ROI is in the robot frame: every point of it must have the organ "
            "below it)"
        ) from None
    return meshes
