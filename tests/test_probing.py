"""The paper's probing procedure under hybrid force/motion control, on the simulated world."""

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from diagrams.probing import MakeProbingDiagram, run_probes
from diagrams.static_probe import StaticProbe
from models import features
from models.scenarios import X_WC, LoadScenario, organ_mesh
from models.world import populate_world
from systems.control import HybridForceController
from systems.estimation.stiffness import fit_probe_stiffness
from systems.procedure import ProbingConfig


def closest_surface(mesh_W, point):
    """The true surface point nearest to a recorded contact, and its normal."""
    p, n = features.closest_surface(mesh_W, [point])
    return p[0], n[0]


def probe_and_check(scenario, targets, mesh=None):
    mesh = organ_mesh(scenario) if mesh is None else mesh
    probing = MakeProbingDiagram(scenario, targets, organ_C=mesh)
    records, simulator = run_probes(probing, len(targets))
    return records, probing, mesh


@pytest.fixture(scope="module")
def artery():
    s = LoadScenario("silicone_artery")
    # One target on the bare tissue, one over the artery, one off the organ.
    targets = [[-0.015, -0.022], [-0.004, -0.006], [0.10, 0.0]]
    records, probing, mesh = probe_and_check(s, targets)
    static = StaticProbe(lambda plant: populate_world(plant, s, mesh), s.probe.radius_m)
    return s, records, probing, mesh, static


def test_probe_on_tissue_follows_the_paper(artery):
    s, records, probing, mesh, static = artery
    r = records[0]
    assert r.status == "ok", r.note
    mesh_W = mesh.copy().apply_transform(X_WC(s))
    p_true, n_true = closest_surface(mesh_W, r.contact_point)
    angle = np.degrees(np.arccos(np.clip(r.normal @ n_true, -1, 1)))
    assert angle < 1.0, f"the normal from f / |f| is {angle:.2f} deg off the mesh normal"
    assert np.linalg.norm(r.contact_point - p_true) < 0.2e-3, "the touch is off the surface"
    depths = (r.contact_point - r.positions) @ r.normal
    np.testing.assert_allclose(np.diff(depths), 0.3e-3, atol=0.02e-3)
    assert r.n_samples == 10
    dynamic = fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal)
    reference = static.stiffness(p_true, n_true)
    assert dynamic.slope_N_per_m == pytest.approx(reference, rel=0.10), (
        "the dynamic probe's line fit should match static posed indentation at the same "
        f"point: {dynamic.slope_N_per_m:.0f} against {reference:.0f} N/m"
    )


def test_over_the_artery_it_reads_stiffer_and_says_where_it_fell_short(artery):
    _, records, _, _, _ = artery
    bare, over = records[0], records[1]
    assert over.status in ("ok", "force_limit"), over.note
    k = [
        fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal).slope_N_per_m
        for r in (bare, over)
    ]
    assert k[1] > 1.5 * k[0], f"over the artery {k[1]:.0f} N/m, bare tissue {k[0]:.0f} N/m"
    # The record says so exactly when the servo fell short of the commanded depth.
    reached = (over.contact_point - over.positions[-1]) @ over.normal
    commanded = over.n_samples * 0.3e-3
    short = commanded - reached > 0.02e-3 * over.n_samples or over.n_samples < 10
    assert bool(over.note) == short, (over.note, reached, commanded)


def test_off_the_organ_is_no_contact(artery):
    s, records, probing, _, _ = artery
    r = records[2]
    assert r.status == "no_contact" and "travel limit" in r.note
    assert r.n_samples == 0 and np.all(np.isnan(r.contact_point))


def test_the_probe_never_passes_through_the_tissue(artery):
    s, records, _, mesh, _ = artery
    mesh_W = mesh.copy().apply_transform(X_WC(s))
    for r in records[:2]:
        if r.n_samples == 0:
            continue
        # The deepest measured surface point is no deeper than the commanded 3 mm + 0.5 mm.
        deepest = np.max((r.contact_point - r.positions) @ r.normal)
        assert deepest <= 3.0e-3 + 0.5e-3
        signed = trimesh.proximity.signed_distance(mesh_W, r.positions)  # + inside
        assert signed.max() <= 3.5e-3


def test_force_is_held_at_half_a_newton_on_a_tilted_patch():
    # A flat slab tilted 15 degrees: the force controller presses along z and
    # the force it holds, f . z, is 0.5 N; the normal is the slab's.
    s = LoadScenario("silicone_artery")
    slab = trimesh.creation.box(extents=[0.12, 0.12, 0.03])
    slab.apply_translation([0, 0, -0.015])
    tilt = trimesh.transformations.rotation_matrix(np.radians(15), [1, 0, 0])
    slab.apply_transform(tilt)
    scene = replace(
        s,
        organ=replace(s.organ, features=[]),
        roi_xy_m=[[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]],
    )
    from pydrake.common.schema import Transform

    scene = replace(scene, X_CR=Transform())
    targets = [[0.0, 0.0]]
    probing = MakeProbingDiagram(scene, targets, organ_C=slab)
    records, simulator = run_probes(probing, 1)
    hold = probing.sequencer.GetOutputPort("hold_force").Eval(
        probing.sequencer.GetMyContextFromRoot(simulator.get_context())
    )
    r = records[0]
    assert r.status == "ok", r.note
    n_true = tilt[:3, :3] @ [0, 0, 1]
    angle = np.degrees(np.arccos(np.clip(r.normal @ n_true, -1, 1)))
    assert angle < 1.0
    assert hold[2] == pytest.approx(0.5, abs=0.01), f"held {hold} N"


def test_a_saturated_sensor_is_a_sensor_fault():
    s = LoadScenario("silicone_artery")
    s = replace(s, sensor=replace(s.sensor, force_saturation_N=0.3))
    records, _, _ = probe_and_check(s, [[-0.015, -0.022]])
    assert records[0].status == "sensor_fault" and "saturated" in records[0].note


def test_controller_gain_must_be_positive():
    with pytest.raises(ValueError, match="positive"):
        HybridForceController(force_gain=0)
    assert ProbingConfig().n_steps == 10 and ProbingConfig().step_m == 0.3e-3


@pytest.mark.parametrize(
    "name, target", [("liver_inclusion", [-0.018, -0.014]), ("multimodal", [-0.005, -0.025])]
)
def test_one_probe_on_each_organ(name, target):
    s = LoadScenario(name)
    mesh = organ_mesh(s)
    probing = MakeProbingDiagram(s, [target], organ_C=mesh)
    records, simulator = run_probes(probing, 1)
    r = records[0]
    assert r.status == "ok", r.note
    hold = probing.sequencer.GetOutputPort("hold_force").Eval(
        probing.sequencer.GetMyContextFromRoot(simulator.get_context())
    )
    assert hold[2] == pytest.approx(0.5, abs=0.01), "the held contact force along z"
    mesh_W = mesh.copy().apply_transform(X_WC(s))
    p_true, n_true = closest_surface(mesh_W, r.contact_point)
    assert np.degrees(np.arccos(np.clip(r.normal @ n_true, -1, 1))) < 1.0
    depths = (r.contact_point - r.positions) @ r.normal
    np.testing.assert_allclose(np.diff(depths), 0.3e-3, atol=0.02e-3)
    static = StaticProbe(lambda plant: populate_world(plant, s, mesh), s.probe.radius_m)
    dynamic = fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal)
    assert dynamic.slope_N_per_m == pytest.approx(static.stiffness(p_true, n_true), rel=0.10)


# Before the touch was fitted without noise too (issue 15), the steps over the
# artery's stiffest spot started 0.05 mm deeper, and on the shipped fTetWild
# mesh the dynamic force dipped at the last step (6.34 then 5.70 N at 2.7 and
# 3.0 mm, where static posing rose: 6.60, 7.26 N). At the fitted touch it
# rises; the mesh defect behind it is likely still there at other depths.
@pytest.mark.parametrize(
    "name, mesher",
    [
        ("multimodal", "ftetwild"),
        ("silicone_artery", "ftetwild"),
        ("liver_inclusion", "ftetwild"),
        ("silicone_artery", "tetgen"),
    ],
)
def test_stable_over_the_stiffest_feature(name, mesher):
    """Over each scenario's stiffest spot the force loop settles and the probe finishes."""
    if mesher == "tetgen":
        pytest.importorskip("tetgen", reason="the opt-in TetGen mesher: pip install -e .[tetgen]")
    s = LoadScenario(name)
    s = replace(s, organ=replace(s.organ, mesher=mesher))
    mesh = organ_mesh(s)
    from diagrams.ground_truth import scenario_ground_truth

    truth = scenario_ground_truth(s, spacing=4e-3)
    stiffest = truth.grid[int(np.argmax(truth.stiffness))]
    probing = MakeProbingDiagram(s, [stiffest], organ_C=mesh)
    records, _ = run_probes(probing, 1)
    r = records[0]
    assert r.status in ("ok", "force_limit"), f"{name}: {r.status}: {r.note}"
    assert r.n_samples >= 5
    forces = np.linalg.norm(r.forces, axis=1)
    assert forces.max() <= probing.config.force_limit_N + 0.5
    assert np.all(np.diff(forces) > 0), "force must rise at every step over stiff tissue"


def test_a_probe_past_its_time_limit_is_a_timeout_and_the_next_one_runs():
    s = LoadScenario("silicone_artery")
    probing = MakeProbingDiagram(s, [[-0.015, -0.022]], ProbingConfig(time_limit_s=0.3))
    records, _ = run_probes(probing, 1)
    assert records[0].status == "timeout" and "0.3 s" in records[0].note
    with pytest.raises(ValueError, match="safe_height_m is not set"):
        from systems.sequencer import ProbeSequencer

        ProbeSequencer(ProbingConfig())


def test_a_steep_flank_is_probed_along_its_normal():
    """A ball aimed at the phantom's 64 degree flank: the 0.5 N press (force
    control along z) leaves it deeper along n than the retreat allows for;
    the re-approach backs off until free, then finds the touch."""
    s = LoadScenario("silicone_artery")
    records, _, mesh = probe_and_check(s, [[0.0207, 0.0204]])
    r = records[0]
    assert r.status == "ok", r.note
    assert np.degrees(np.arccos(r.normal[2])) > 60
    mesh_W = mesh.copy().apply_transform(X_WC(s))
    p_true, n_true = closest_surface(mesh_W, r.contact_point)
    assert np.degrees(np.arccos(np.clip(r.normal @ n_true, -1, 1))) < 2.0
    assert np.linalg.norm(r.contact_point - p_true) < 0.3e-3


def test_under_sensor_noise_the_touch_is_found_at_the_surface():
    # Example 2's sensor (0.1 N, 0.3 mm): a threshold that stands out of the
    # noise is crossed about 0.9 mm into the tissue; the onset fitted to the
    # re-approach is at the surface, give or take the position noise.
    s = LoadScenario("multimodal_noisy")
    assert s.sensor.force_noise_N == pytest.approx(0.1)
    from systems.estimation.domain import RegionOfInterest

    targets = RegionOfInterest(s.roi_xy_m).initial_design(n_interior=2)
    records, probing, mesh = probe_and_check(s, targets)
    mesh_W = mesh.copy().apply_transform(X_WC(s))
    depths = []
    for r in records:
        assert r.status in ("ok", "force_limit"), r.note
        p, n = closest_surface(mesh_W, r.contact_point)
        depths.append(float((p - r.contact_point) @ n))  # > 0: inside the surface
    assert abs(np.mean(depths)) < 0.35e-3, np.round(np.array(depths) * 1e3, 2)
    assert np.max(np.abs(depths)) < 1.0e-3
