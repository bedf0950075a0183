import numpy as np
import pytest
import trimesh
from conftest import paper_targets

from systems.estimation.metrics import registration_rms
from systems.estimation.pose import pose_from_parameters, transform_points
from systems.estimation.registration import (
    RegistrationError,
    arun,
    cmu_register,
)
from systems.estimation.surface import SurfaceModel
from systems.estimation.synthetic import (
    PAPER_NOISE,
    PAPER_X_CR,
    random_pose,
    roi_over_apex,
    simulate_probes,
)


def probed_points(records):
    return np.vstack([r.positions for r in records if r.status == "ok"])


@pytest.mark.parametrize("seed", range(5))
def test_arun_recovers_a_known_transform_without_reflection(seed):
    rng = np.random.default_rng(seed)
    T = pose_from_parameters(np.concatenate([rng.normal(0, 0.05, 3), rng.normal(0, 1, 3)]))
    P = rng.normal(size=(30, 3))
    np.testing.assert_allclose(arun(P, transform_points(T, P)), T, atol=1e-12)
    # Coplanar points admit a reflection; Arun's correction must refuse it.
    P[:, 2] = 0
    T_fit = arun(P, transform_points(T, P))
    assert np.linalg.det(T_fit[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(T_fit, T, atol=1e-10)


def test_closest_points_on_a_sphere(phantom):
    sphere = SurfaceModel(trimesh.creation.icosphere(subdivisions=4, radius=0.05))
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    points = dirs * rng.uniform(0.03, 0.07, (200, 1))
    closest, normals, dist, _ = sphere.closest(points)
    # The mesh is inscribed in the sphere: within its chord error (0.15 mm).
    assert np.all(np.abs(dist - np.abs(np.linalg.norm(points, axis=1) - 0.05)) < 2e-4)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.all(np.sum(normals * dirs, axis=1) > 0.99)  # outward


def test_blended_normals_follow_a_coarse_spheres_curvature_and_face_normals_do_not():
    """``smooth_normals`` (``analysis.touch_bias_drop --compare normals``):
    on an 80-triangle sphere the vertex normals blended at the closest point
    are the sphere's radial normal (within a degree: on a sphere the blend
    is radial); the face normals are up to about 20 degrees off near the
    vertices. The closest points are the same."""
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    face, smooth = SurfaceModel(mesh), SurfaceModel(mesh, smooth_normals=True)
    dirs = np.random.default_rng(1).normal(size=(500, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    points = 0.05 * dirs
    c_face, n_face, _, _ = face.closest(points)
    c_smooth, n_smooth, _, _ = smooth.closest(points)
    np.testing.assert_array_equal(c_face, c_smooth)
    np.testing.assert_allclose(np.linalg.norm(n_smooth, axis=1), 1.0)
    radial = c_smooth / np.linalg.norm(c_smooth, axis=1, keepdims=True)

    def off_deg(n):
        return np.degrees(np.arccos(np.clip(np.sum(n * radial, axis=1), -1, 1)))

    assert off_deg(n_face).max() > 15.0
    assert off_deg(n_smooth).max() < 1.0


@pytest.mark.parametrize("noise", [False, True], ids=["noise-free", "paper-noise"])
def test_cmu_recovers_the_paper_transform(phantom, noise):
    """Table II's Examples 1-3 pose, from the identity guess, on a curved organ.

    Two things decide whether 0.5 mm is reachable, both made explicit: the
    surface's curvature (the condition number of the 6x6 normal matrix: near
    20 on this organ's top, about 100 on a gentler one, whose noise floor is
    0.7 mm), and the stiffness (500 N/m: a 3 mm probe spans 1.5 N, well
    above the 0.1 N force noise; see analysis/registration_accuracy.py for
    the fall toward 40 N/m).
    """
    rng = np.random.default_rng(11)
    roi = roi_over_apex(PAPER_X_CR)
    records = simulate_probes(
        phantom,
        PAPER_X_CR,
        paper_targets(roi),
        500.0,
        rng=rng,
        **(PAPER_NOISE if noise else {}),
    )
    result = cmu_register(phantom, records, initial_guess=np.eye(4))
    rms = registration_rms(result.transform, PAPER_X_CR, probed_points(records))
    print(f"RMS {rms * 1e3:.3f} mm, condition number {result.condition_number:.1f}")
    assert result.condition_number < 50, "the ROI must be curved enough"
    assert result.converged
    assert rms <= (0.05e-3 if not noise else 0.5e-3)
    assert len(result.residuals) == len(probed_points(records))


def test_random_poses_are_recovered_from_the_identity(phantom):
    """Poses up to 20 degrees and 20 mm, noise-free: all must register."""
    rng = np.random.default_rng(5)
    successes = 0
    trials = 6
    for _ in range(trials):
        T = random_pose(rng)
        records = simulate_probes(phantom, T, paper_targets(roi_over_apex(T), 60), 500.0)
        result = cmu_register(phantom, records)
        successes += registration_rms(result.transform, T, probed_points(records)) < 0.1e-3
    assert successes == trials


def test_flat_plane_is_unobservable_and_says_so():
    plane = trimesh.creation.box(extents=[0.2, 0.2, 0.02])
    plane.apply_translation([0, 0, -0.01])
    T = pose_from_parameters([1e-3, 2e-3, 0, 0, 0, 0])
    records = simulate_probes(plane, T, paper_targets(roi_over_apex(T), 40), 500.0)
    with pytest.raises(RegistrationError, match="translation along"):
        cmu_register(plane, records)


def test_bad_probes_are_left_out_with_reasons(phantom):
    records = simulate_probes(
        phantom, PAPER_X_CR, paper_targets(roi_over_apex(PAPER_X_CR), 30), 500.0
    )
    records[3].positions[2] = np.nan
    records[4].forces[:] = -records[4].forces  # a negative slope
    result = cmu_register(phantom, records)
    reasons = dict(result.rejected)
    assert "NaN" in reasons[3]
    assert "non-positive stiffness" in reasons[4]
    assert len(result.sets) == 28


def test_too_few_duplicate_and_nan_probes_are_errors(phantom):
    records = simulate_probes(
        phantom, PAPER_X_CR, paper_targets(roi_over_apex(PAPER_X_CR), 20), 500.0
    )
    with pytest.raises(RegistrationError, match="need at least 3"):
        cmu_register(phantom, records[:2])
    for r in records:
        r.forces[:] = np.nan
    with pytest.raises(RegistrationError, match="NaN"):
        cmu_register(phantom, records)
    copies = simulate_probes(
        phantom, PAPER_X_CR, paper_targets(roi_over_apex(PAPER_X_CR), 20), 500.0
    )
    with pytest.raises(RegistrationError, match="more than once"):
        cmu_register(phantom, copies + copies[:1])
    copies[1].probe_id = 99
    with pytest.raises(RegistrationError, match="identical measurements"):
        cmu_register(
            phantom, copies + [copies[1].__class__(**{**copies[1].__dict__, "probe_id": 100})]
        )
    with pytest.raises(RegistrationError, match="rigid"):
        cmu_register(phantom, copies, initial_guesses=[np.diag([1.0, 1.0, -1.0, 1.0])])


def test_a_mesh_that_is_not_a_mesh_is_refused(tmp_path):
    with pytest.raises(RegistrationError, match="no triangle faces"):
        SurfaceModel(trimesh.PointCloud(np.random.default_rng(0).normal(size=(10, 3))))
    bad = tmp_path / "organ.obj"
    bad.write_text("this is not an OBJ file\n")
    with pytest.raises(RegistrationError):
        SurfaceModel.load(bad)
    with pytest.raises(RegistrationError, match="no CAD mesh"):
        SurfaceModel.load(tmp_path / "missing.obj")


def test_a_stiffening_contact_biases_the_papers_depth_model_and_not_the_affine_one(phantom):
    """F ~ d^2 (a ball on hydroelastic or Hertzian tissue): F / c reads the depth
    short, the line's intercept corrects it."""
    rng = np.random.default_rng(5)
    roi = roi_over_apex(PAPER_X_CR)
    records = simulate_probes(phantom, PAPER_X_CR, paper_targets(roi, 60), 500.0, rng=rng)
    for r in records:
        if r.status != "ok":
            continue
        depth = (r.contact_point - r.positions) @ r.normal  # the true indentation
        r.forces = np.outer(500.0 * depth**2 / 3e-3, r.normal)  # same force at 3 mm
    points = probed_points(records)
    rms = {}
    for model in ("linear", "affine"):
        result = cmu_register(phantom, records, deformation=model)
        rms[model] = registration_rms(result.transform, PAPER_X_CR, points)
    assert rms["affine"] < 0.1e-3, rms
    assert rms["linear"] > 3 * rms["affine"], rms
    with pytest.raises(ValueError, match="'affine', 'linear'"):
        cmu_register(phantom, records, deformation="hertz")


def test_the_search_table_tells_the_searchs_misses_from_the_datas():
    """``analysis.registration_search``'s classification of the runs above
    1.5x their floor: the truth's own minimum, another that fits as well,
    or one that fits worse (the search's miss)."""
    from analysis.registration_search import summarize

    def row(mode, same, as_well, floor=0.5):
        return {
            "organ": "o",
            "noise": "paper",
            "rms_mode_mm": mode,
            "rms_mean_mm": mode,
            "rms_truth_minimum_mm": 0.5,
            "floor_mm": floor,
            "truth_minimum_floor_mm": floor,
            "chosen_is_truths_minimum": same,
            "chosen_fits_as_well": as_well,
            "trusted_mode": False,
            "trusted_mean": False,
        }

    rows = [row(0.6, True, True), row(1.0, True, False), row(2.0, False, True)]
    rows += [row(3.0, False, False), row(2.5, False, False)]
    line = summarize(rows).splitlines()[-1].split("|")[1:-1]
    # runs 5, above 1.5x floor 4: the truth's 1, as well 1, worse 2.
    assert [c.strip() for c in line[2:3] + line[11:15]] == ["5", "4", "1", "1", "2"]
