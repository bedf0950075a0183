"""The simulated world: hydroelastic forces, tissue uniformity, features, sensing, scenarios."""

import os
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from pydrake.math import RigidTransform

from diagrams.static_probe import PAPER_DEPTHS, StaticProbe
from models.data import data_dir
from models.features import top_surface
from models.scenarios import (
    X_WC,
    LoadScenario,
    ScenarioError,
    StiffFeature,
    organ_mesh,
    scenario_names,
)
from models.world import AddCartesianProbe, AddTissue, populate_world
from systems.estimation.domain import RegionOfInterest
from systems.estimation.stiffness import fit_stiffness

SLAB_E = 1e5
SLAB_H = 0.015  # an 80 x 80 x 30 mm box: its largest inner distance is half its height


def slab_probe(radius=9e-3, hint=1e-3):
    slab = trimesh.creation.box(extents=[0.08, 0.08, 0.03])
    slab.apply_translation([0, 0, -0.015])  # top at z = 0

    def build(plant):
        robot = AddCartesianProbe(plant, radius, resolution_hint=hint)
        return robot, AddTissue(plant, slab, RigidTransform(), SLAB_E, name="slab")

    return StaticProbe(build, radius)


def cap_force(g, R, d):
    """Hydroelastic theory: a rigid sphere in a linear pressure field p = g * depth.

    The force is g times the volume of the immersed cap, pi d^2 (R - d / 3);
    its first term is the pi g R d^2 of a shallow indentation.
    """
    return np.pi * g * d**2 * (R - d / 3)


@pytest.fixture(scope="module")
def slab():
    return slab_probe()


def test_flat_patch_force_follows_hydroelastic_theory(slab):
    g = SLAB_E / SLAB_H
    R = 9e-3
    forces = slab.indent([0.003, -0.002, 0.0], [0, 0, 1])
    np.testing.assert_allclose(forces[:, :2], 0, atol=1e-9)  # frictionless, flat: normal only
    theory = cap_force(g, R, PAPER_DEPTHS)
    ratio = forces[:, 2] / theory
    deep = PAPER_DEPTHS >= 1.2e-3
    assert np.all(np.abs(ratio[deep] - 1) < 0.03), (
        f"F / (pi g d^2 (R - d/3)) = {ratio.round(3)}: past 1.2 mm the probe's 1 mm "
        "tessellation should cost under 3% (more at shallower depths, where the cap has few "
        "facets)"
    )
    slope = fit_stiffness(PAPER_DEPTHS, forces[:, 2]).slope_N_per_m
    slope_theory = fit_stiffness(PAPER_DEPTHS, theory).slope_N_per_m
    assert slope == pytest.approx(slope_theory, rel=0.03)
    # pi g R d^2 alone overstates the protocol's slope by about 12 % (d/3R at 3 mm).
    shallow = fit_stiffness(PAPER_DEPTHS, np.pi * g * R * PAPER_DEPTHS**2).slope_N_per_m
    assert slope < 0.92 * shallow


def test_finer_probe_tessellation_converges():
    fine = slab_probe(hint=0.5e-3)
    forces = fine.indent([0.0, 0.0, 0.0], [0, 0, 1])[:, 2]
    ratio = forces / cap_force(SLAB_E / SLAB_H, 9e-3, PAPER_DEPTHS)
    assert np.all(np.abs(ratio - 1) < 0.03), f"0.5 mm hint: {ratio.round(3)}"


def first_force_offsets(hint, tilts_deg=(0, 20, 28, 42, 50, 65), step=2e-6):
    """How far past the geometric contact the tessellated ball first feels a
    tilted slab, pressed along the slab's normal, at several tilts (m; > 0:
    late). The slab's faces are planes, so the tissue adds no error of its
    own: what is left is the ball's, a polyhedron inside its sphere."""
    from pydrake.math import RollPitchYaw

    radius = 9e-3
    slab = trimesh.creation.box(extents=[0.08, 0.08, 0.03])
    slab.apply_translation([0, 0, -0.015])
    offsets = []
    for tilt in tilts_deg:
        X = RigidTransform(RollPitchYaw(np.radians(tilt), 0, np.radians(0.3 * tilt)), [0, 0, 0])

        def build(plant, X=X):
            robot = AddCartesianProbe(plant, radius, resolution_hint=hint)
            return robot, AddTissue(plant, slab, X, SLAB_E, name="slab")

        query = StaticProbe(build, radius).query()
        n = X.rotation().matrix()[:, 2]
        u = np.arange(0.2e-3, -0.3e-3, -step)  # the ball centre's height over the plane less r
        forces = np.array([query.force((radius + ui) * n) @ n for ui in u])
        offsets.append(-u[np.argmax(forces > 1e-9)])
    return np.array(offsets)


def test_probe_tessellation_touches_where_the_sphere_would():
    # The touch is where the force begins; a tessellated ball begins late, by
    # up to its facets' sag, and by an amount that depends on which facet
    # meets the tissue: on a curved organ that reads as a surface the pose
    # cannot fit (a 2 mm hint on the 9 mm ball: noise-free touches 0.07 mm
    # deep on a 15 mm curvature radius, and the registration 0.65 mm off;
    # a 1 mm hint: 0.02 mm and 0.08 mm). Measured here on planes: up to
    # 0.024 mm late at 1 mm, 0.06 mm at 2 mm, 0.006 mm at 0.5 mm.
    fine = first_force_offsets(1e-3)
    assert np.all(np.abs(fine) < 0.03e-3), f"1 mm hint: first force {fine * 1e3} mm late"
    coarse = first_force_offsets(2e-3)
    assert np.max(coarse) > 0.04e-3, f"2 mm hint: first force {coarse * 1e3} mm late"


def test_the_field_is_uniform_on_the_slab_and_drops_at_its_side_wall(slab):
    g = SLAB_E / SLAB_H
    centre = slab.pressure_gradient([0.0, 0.0, 0.0], [0, 0, 1])
    assert centre == pytest.approx(g, rel=0.01)
    # 3 mm from the side wall the field feels that boundary too (zero pressure
    # on every boundary face): a probe there reads softer. How much depends on
    # the tetrahedra by the wall: 0.70 or 0.80 of the middle over four fresh
    # fTetWild meshes of this slab (it is not deterministic), lower with TetGen.
    edge = slab.force([0.037, 0.0, 9e-3 - 2e-3])[2]
    middle = slab.force([0.0, 0.0, 9e-3 - 2e-3])[2]
    assert edge < 0.9 * middle


@pytest.fixture(scope="module")
def scenarios():
    return {name: LoadScenario(name) for name in scenario_names()}


@pytest.fixture(scope="module")
def probes(scenarios):
    out = {}
    for name, s in scenarios.items():
        mesh = organ_mesh(s)
        out[name] = (
            StaticProbe(lambda plant, s=s, m=mesh: populate_world(plant, s, m), s.probe.radius_m),
            mesh,
        )
    return out


def test_the_paper_scenarios_are_there(scenarios):
    assert list(scenarios) == [
        "multimodal",
        "multimodal_noisy",
        "silicone_artery",
        "liver_inclusion",
    ]
    noisy = scenarios["multimodal_noisy"].sensor
    assert (noisy.position_noise_m, noisy.force_noise_N) == (3e-4, 0.1)
    assert scenarios["liver_inclusion"].probe.radius_m == 6.3e-3
    assert len(scenarios["liver_inclusion"].roi_xy_m) == 7


def roi_surface(scenario, mesh, spacing=4e-3):
    grid = RegionOfInterest(scenario.roi_xy_m).grid(spacing=spacing)
    return top_surface(mesh.copy().apply_transform(X_WC(scenario)), grid)


@pytest.mark.parametrize("name", ["silicone_artery", "liver_inclusion"])
def test_base_tissue_is_uniform_over_the_roi(scenarios, name):
    # The organ alone: away from features the material must be the same everywhere.
    s = scenarios[name]
    bare = replace(s, organ=replace(s.organ, features=[]))
    mesh = organ_mesh(bare)
    probe = StaticProbe(lambda plant: populate_world(plant, bare, mesh), s.probe.radius_m)
    points, normals = roi_surface(bare, mesh)
    g = np.array([probe.pressure_gradient(p, n) for p, n in zip(points, normals, strict=True)])
    spread = np.abs(g / np.median(g) - 1).max()
    assert spread < 0.05, (
        f"{name}: the pressure gradient under the probe varies by {spread:.1%} over the "
        "ROI; the tet mesh or a near boundary face distorts the field"
    )
    # The paper's line fit also follows the surface's curvature: report-level
    # variation, bounded here so a change of organ shape is noticed.
    k = np.array([probe.stiffness(p, n) for p, n in zip(points[::3], normals[::3], strict=True)])
    assert np.abs(k / np.median(k) - 1).max() < 0.2


def feature_anchor_W(scenario, feature, mesh):
    """A surface point (world) right above the middle of a feature."""
    if feature.kind == "blob":
        xy = feature.center_xy_m
    elif feature.kind == "tube":
        path = np.asarray(feature.path_xy_m)
        xy = 0.5 * (path[1] + path[2]) if len(path) > 2 else path.mean(axis=0)
    else:
        xy = np.mean(feature.polygon_xy_m, axis=0)
    p_C, n_C = top_surface(mesh, [xy])
    T = X_WC(scenario)
    return T[:3, :3] @ p_C[0] + T[:3, 3], T[:3, :3] @ n_C[0]


@pytest.mark.parametrize("name", ["multimodal", "silicone_artery", "liver_inclusion"])
def test_each_feature_is_stiff_where_the_scenario_puts_it(scenarios, probes, name):
    s = scenarios[name]
    probe, mesh = probes[name]
    points, normals = roi_surface(s, mesh, spacing=6e-3)
    k = np.array([probe.stiffness(p, n) for p, n in zip(points, normals, strict=True)])
    baseline = np.median(k)
    for i, f in enumerate(s.organ.features):
        p, n = feature_anchor_W(s, f, mesh)
        contrast = probe.stiffness(p, n) / baseline
        assert contrast >= 3.0, f"{name} feature {i} ({f.kind}): only {contrast:.1f}x"
        assert contrast <= 15.0, f"{name} feature {i}: {contrast:.1f}x, beyond the real data"


def test_force_direction_is_the_surface_normal(scenarios, probes):
    s = scenarios["silicone_artery"]
    probe, mesh = probes["silicone_artery"]
    points, normals = roi_surface(s, mesh, spacing=8e-3)
    for p, n in zip(points, normals, strict=True):
        f = probe.indent(p, n, [1.5e-3])[0]
        if probe.stiffness(p, n, [1e-3, 2e-3, 3e-3]) > 1500:  # over the artery: skip
            continue
        angle = np.degrees(np.arccos(np.clip(f @ n / np.linalg.norm(f), -1, 1)))
        assert angle < 1.0, f"force {angle:.2f} deg off the normal at {p}"


def test_the_external_liver_works_through_the_same_builder():
    path = os.path.join(data_dir(), "organs", "liver-smooth.obj")
    if not os.path.exists(path):
        pytest.skip(f"{path} is absent: the shared data is not on this machine")
    s = LoadScenario(
        data=f"""
organ:
  generator: ""
  mesh_file: {path}
  mesh_scale: 0.0313
  mesh_transform:
    rotation: !Rpy {{ deg: [90, 0, 0] }}
  base_modulus_Pa: 1.0e5
probe: {{ radius_m: 0.0063 }}
roi_xy_m: [[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]]
"""
    )
    mesh = organ_mesh(s)
    assert 0.15 < mesh.extents.max() < 0.25  # a 200 mm liver
    probe = StaticProbe(lambda plant: populate_world(plant, s, mesh), s.probe.radius_m)
    points, normals = roi_surface(s, mesh, spacing=10e-3)
    for p, n in zip(points, normals, strict=True):
        f = probe.indent(p, n) @ n
        assert np.all(np.diff(f) > 0), f"force not rising with depth at {p}: {f}"
        slope = fit_stiffness(PAPER_DEPTHS, f).slope_N_per_m
        assert 20 < slope < 2000


def test_bad_scenarios_name_the_field(tmp_path):
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'.*multimodal"):
        LoadScenario("nope")
    with pytest.raises(ScenarioError, match="bogus"):
        LoadScenario(data="bogus: 1\nroi_xy_m: [[0, 0], [1, 0], [0, 1]]")
    with pytest.raises(ScenarioError, match="organ.base_modulus_Pa"):
        LoadScenario(data="organ: { base_modulus_Pa: -5 }\nroi_xy_m: [[0, 0], [1, 0], [0, 1]]")
    with pytest.raises(ScenarioError, match=r"features\[0\].modulus_Pa"):
        LoadScenario(
            data="""
organ:
  features:
    - { kind: blob, modulus_Pa: -1, center_xy_m: [0, 0], semi_axes_m: [1, 1, 1] }
roi_xy_m: [[0, 0], [1, 0], [0, 1]]"""
        )
    base = LoadScenario("silicone_artery")
    mesh = organ_mesh(base)

    def build(s, organ=mesh):
        return StaticProbe(lambda plant: populate_world(plant, s, organ), s.probe.radius_m)

    off_organ = StiffFeature(kind="blob", center_xy_m=[0.2, 0.0], semi_axes_m=[3e-3] * 3)
    with pytest.raises(ScenarioError, match=r"features\[0\].*not above the organ"):
        build(replace(base, organ=replace(base.organ, features=[off_organ])))
    too_deep = StiffFeature(kind="blob", center_xy_m=[0, 0], semi_axes_m=[5e-3, 5e-3, 0.03])
    with pytest.raises(ScenarioError, match=r"features\[0\].*outside the organ"):
        build(replace(base, organ=replace(base.organ, features=[too_deep])))
    with pytest.raises(ScenarioError, match="roi_xy_m.*not above the organ"):
        build(replace(base, roi_xy_m=[[0.0, 0.0], [0.2, 0.0], [0.2, 0.1]]))
    open_mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    open_mesh.update_faces(np.arange(len(open_mesh.faces)) != 0)
    path = tmp_path / "open.stl"
    open_mesh.export(path)
    s = LoadScenario(
        data=f"organ: {{ generator: '', mesh_file: {path} }}\n"
        "roi_xy_m: [[-0.01, -0.01], [0.01, -0.01], [0, 0.01]]"
    )
    with pytest.raises(ScenarioError, match="not closed"):
        build(s, organ_mesh(s))


def held_probe_sim(p_WB, sensor, duration=0.3):
    """A discrete plant on the slab with the probe held at p_WB by the robot's PD."""
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import VectorLogSink

    from systems.sensors import AddProbeSensors

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="lagged"), builder
    )
    slab = trimesh.creation.box(extents=[0.08, 0.08, 0.03])
    slab.apply_translation([0, 0, -0.015])
    robot = AddCartesianProbe(plant, 9e-3)
    AddTissue(plant, slab, RigidTransform(), SLAB_E, name="slab")
    plant.Finalize()
    wrench, position, true_wrench = AddProbeSensors(builder, plant, robot, sensor)
    logs = [builder.AddSystem(VectorLogSink(n)) for n in (6, 3, 6)]
    for port, log in zip((wrench, position, true_wrench), logs, strict=True):
        builder.Connect(port, log.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.get_desired_state_input_port(robot).FixValue(plant_context, np.r_[p_WB, 0, 0, 0])
    weight = 9.81 * sum(
        plant.GetBodyByName(b, robot).default_mass() for b in ("z_carriage", "tool")
    )
    plant.get_actuation_input_port(robot).FixValue(plant_context, [0.0, 0.0, weight])
    plant.SetPositions(plant_context, robot, p_WB)
    simulator.AdvanceTo(duration)
    return [log.FindLog(context).data().T for log in logs]


def test_sensor_reads_the_static_force_and_its_noise_is_seeded(slab):
    from models.scenarios import SensorConfig

    p_WB = np.array([0.0, 0.0, 9e-3 - 2e-3])
    static = slab.force(p_WB)
    wrench, position, _ = held_probe_sim(p_WB, SensorConfig())
    settled = wrench[-100:]
    np.testing.assert_allclose(settled[:, 3:].mean(axis=0), static, atol=2e-3 * np.abs(static[2]))
    np.testing.assert_allclose(settled[:, :3], 0, atol=1e-6)  # a centred normal push
    np.testing.assert_allclose(position[-1], p_WB, atol=1e-5)

    noisy = SensorConfig(force_noise_N=0.1, position_noise_m=3e-4, seed=7)
    a = held_probe_sim(p_WB, noisy)
    b = held_probe_sim(p_WB, noisy)
    np.testing.assert_array_equal(a[0], b[0])  # the same seed, the same readings
    c = held_probe_sim(p_WB, replace(noisy, seed=8))
    assert not np.array_equal(a[0], c[0])
    force_error = a[0][100:, 3:] - a[2][100:, 3:]
    assert np.std(force_error) == pytest.approx(0.1, rel=0.15)
    assert np.std(a[1][100:] - p_WB) == pytest.approx(3e-4, rel=0.15)

    clipped = held_probe_sim(p_WB, SensorConfig(force_saturation_N=0.5))[0]
    assert clipped[-1, 5] == pytest.approx(0.5) and static[2] > 0.6


def read_vtk(path):
    with open(path) as f:
        lines = f.read().split("\n")
    i = next(k for k, line in enumerate(lines) if line.startswith("POINTS"))
    n = int(lines[i].split()[1])
    points = np.array([list(map(float, line.split())) for line in lines[i + 1 : i + 1 + n]])
    j = next(k for k, line in enumerate(lines) if line.startswith("CELLS"))
    m = int(lines[j].split()[1])
    cells = np.array([list(map(int, line.split()))[1:] for line in lines[j + 1 : j + 1 + m]])
    return points, cells


def boundary_of(vtk_path):
    """The boundary faces of a tetrahedral .vtk, as a trimesh."""
    points, tets = read_vtk(vtk_path)
    faces = np.vstack(
        [tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]]
    )
    _, inverse, counts = np.unique(
        np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True
    )
    return trimesh.Trimesh(points, faces[counts[inverse.ravel()] == 1], process=False)


@pytest.mark.parametrize("mesher", ["ftetwild", "tetgen"])
def test_collision_surface_is_the_organ_mesh_and_is_cached(
    scenarios, tmp_path, mesher, monkeypatch
):
    from models.tetmesh import compliant_mesh_files

    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # the meshers write scratch files: not here

    if mesher == "tetgen":
        pytest.importorskip("tetgen", reason="the opt-in TetGen mesher: pip install -e .[tetgen]")
    s = scenarios["silicone_artery"]
    mesh = organ_mesh(s)
    volume = s.organ.max_tet_volume_m3

    def files(m):
        return compliant_mesh_files(m, volume, directory=str(tmp_path), mesher=mesher)

    first, again = files(mesh), files(mesh)
    assert not first["cached"] and again["cached"] and again["vtk"] == first["vtk"]
    assert not list(cwd.iterdir()), f"{mesher} left {list(cwd.iterdir())} in the working folder"
    moved = mesh.copy().apply_translation([1e-4, 0, 0])
    assert files(moved)["key"] != first["key"]
    # The same surface to its last bits (another machine's sin and cos): the
    # same cache entry, so the same shipped tetrahedra.
    ulp = mesh.copy()
    ulp.vertices = np.nextafter(mesh.vertices, np.inf)
    assert not np.array_equal(ulp.vertices, mesh.vertices)
    same = files(ulp)
    assert same["cached"] and same["key"] == first["key"]
    surface = boundary_of(first["vtk"])
    assert surface.is_watertight, "the tetrahedra's boundary is a closed surface"
    boundary = surface.vertices[np.unique(surface.faces)]
    # Over the probed top (the ROI and a probe's radius around it, in C), both
    # ways: the organ's surface to the collision surface, and back.
    v = mesh.vertices
    top_v = v[(np.hypot(v[:, 0], v[:, 1]) < 0.035) & (v[:, 2] > -0.01)]
    _, to_boundary, _ = trimesh.proximity.closest_point(surface, top_v)
    _, to_organ, _ = trimesh.proximity.closest_point(mesh, boundary)
    top = (np.hypot(boundary[:, 0], boundary[:, 1]) < 0.035) & (boundary[:, 2] > -0.01)
    assert top.sum() > 300 and len(top_v) > 500
    bound = 1e-6 if mesher == "tetgen" else 0.1e-3  # TetGen keeps the input's vertices
    assert to_boundary.max() < bound, (
        f"{mesher}: an organ point of the ROI is {to_boundary.max() * 1e3:.4f} mm off the "
        "collision surface"
    )
    assert to_organ[top].max() < bound
    # Elsewhere TetGen may merge nearly coplanar coarse facets, and fTetWild
    # keeps its boundary within its envelope: within a fraction of a mm.
    assert to_organ.max() < 0.5e-3


def test_two_processes_meshing_one_surface_share_one_mesh(tmp_path):
    # fTetWild is not deterministic: without the cache's lock, two workers
    # of a sweep meshing the same organ would each simulate their own tissue.
    import subprocess
    import sys

    code = (
        "import sys, trimesh\n"
        "from models.tetmesh import compliant_mesh_files\n"
        "m = trimesh.creation.icosphere(subdivisions=3, radius=0.02)\n"
        f"f = compliant_mesh_files(m, 1e-6, name='s', directory={str(tmp_path)!r})\n"
        "print(f['digest'], f['cached'])\n"
    )
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    procs = [
        subprocess.Popen([sys.executable, "-c", code], cwd=repo, stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300)[0].split()[-2:] for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs[0][0] == outs[1][0], f"two meshes of one surface: {outs}"
    assert sorted(o[1] for o in outs) == ["False", "True"], "one made it, the other read it"


def test_the_package_scenarios_ship_their_tetrahedra(tmp_path):
    # Every machine simulates the same tissue for the package's scenarios: an
    # empty cache takes the shipped mesh rather than meshing anew.
    import hashlib

    from models.tetmesh import SHIPPED_DIR, compliant_mesh_files

    s = LoadScenario("silicone_artery")
    files = compliant_mesh_files(
        organ_mesh(s), s.organ.max_tet_volume_m3, name="organ", directory=str(tmp_path)
    )
    shipped = os.path.join(SHIPPED_DIR, os.path.basename(files["vtk"]))
    assert os.path.exists(shipped), "the shipped meshes are out of date: see models/meshes"
    with open(shipped, "rb") as f:
        assert files["digest"] == hashlib.sha1(f.read()).hexdigest()[:16]
