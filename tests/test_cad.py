"""A CAD model that differs from the organ: its deviation, and what the registration says of it."""

import csv
import dataclasses

import numpy as np
import pytest
from conftest import paper_targets

from models.cad import CadConfig, cad_model
from models.organs import phantom_organ
from systems.estimation.metrics import registration_rms
from systems.estimation.point_to_plane import TrustLimits
from systems.estimation.registration import register
from systems.estimation.surface import SurfaceModel
from systems.estimation.synthetic import PAPER_X_CR, roi_over_apex, simulate_probes


@pytest.fixture(scope="module")
def organ():
    return phantom_organ()


def test_an_exact_cad_is_the_organ_itself(organ):
    assert cad_model(organ, CadConfig()) is organ


@pytest.mark.parametrize("amplitude", [0.3e-3, 1e-3])
def test_the_deviation_is_smooth_along_the_normals_and_as_large_as_asked(organ, amplitude):
    cad = cad_model(organ, CadConfig(deviation_m=amplitude), seed=4)
    d = np.einsum("ij,ij->i", cad.vertices - organ.vertices, organ.vertex_normals)
    assert np.max(np.abs(d)) == pytest.approx(amplitude, rel=1e-9)
    # Along the normals only.
    np.testing.assert_allclose(
        cad.vertices - organ.vertices, d[:, None] * organ.vertex_normals, atol=1e-12
    )
    # Smooth: along each edge the deviation changes by at most its gradient
    # bound, 2 pi / 20 mm times the amplitude times the edge length (x 6
    # waves, normalized by the field's peak >= 1).
    e = organ.edges_unique
    length = np.linalg.norm(organ.vertices[e[:, 0]] - organ.vertices[e[:, 1]], axis=1)
    slope = np.abs(d[e[:, 0]] - d[e[:, 1]]) / length
    assert slope.max() < 6 * 2 * np.pi / 0.02 * amplitude
    # Seeded: the same draw again, another for another seed.
    np.testing.assert_array_equal(
        cad.vertices, cad_model(organ, CadConfig(deviation_m=amplitude), 4).vertices
    )
    assert not np.allclose(
        cad.vertices, cad_model(organ, CadConfig(deviation_m=amplitude), 5).vertices
    )


def test_a_scale_error_scales_the_model(organ):
    cad = cad_model(organ, CadConfig(scale_error=0.02))
    np.testing.assert_allclose(cad.extents, 1.02 * organ.extents, rtol=1e-9)


def test_bad_cad_settings_are_named():
    with pytest.raises(ValueError, match="cad.deviation_m"):
        CadConfig(deviation_m=-1e-3).validate()
    with pytest.raises(ValueError, match="cad.wavelength_range_m"):
        CadConfig(wavelength_range_m=[0.04, 0.02]).validate()


def test_a_mismatched_cad_costs_accuracy_and_the_uncertainty_says_so(organ):
    """Noise-free touches on the organ, registered to the exact and to a 1 mm deviated CAD."""
    targets = paper_targets(roi_over_apex(PAPER_X_CR, 0.018), 80, 0)
    records = [
        r
        for r in simulate_probes(SurfaceModel(organ), PAPER_X_CR, targets, 500.0)
        if r.status == "ok"
    ]
    points = np.vstack([r.positions for r in records])
    noise = 0.05e-3  # what the touches' noise is claimed to be
    exact = register(SurfaceModel(organ), records, noise_m=noise)
    assert registration_rms(exact.transform, PAPER_X_CR, points) < 1e-5
    assert exact.uncertainty.trusted
    cad = SurfaceModel(cad_model(organ, CadConfig(deviation_m=1e-3), seed=1))
    off = register(cad, records, noise_m=noise)
    assert registration_rms(off.transform, PAPER_X_CR, points) > 0.1e-3
    assert not off.uncertainty.trusted
    assert any("disagree" in r for r in off.uncertainty.reasons)
    # Without a claimed noise, the residuals' spatial correlation tells it.
    plain = register(cad, records).uncertainty
    assert plain.residual_correlation > 0.5
    assert any("correlate" in r for r in plain.reasons)


@pytest.mark.parametrize("seed", [1, 3])
def test_a_stated_cad_error_is_checked_against_the_residuals(organ, seed):
    """Told the model's error, the registration expects smooth residuals and
    does not flag them for it; told a third of it, the residuals' smooth part is
    larger than the statement allows, and the flag says so (its bound trusts
    the statement, and is then about half the right one's)."""
    targets = paper_targets(roi_over_apex(PAPER_X_CR, 0.018), 80, 0)
    records = [
        r
        for r in simulate_probes(SurfaceModel(organ), PAPER_X_CR, targets, 500.0)
        if r.status == "ok"
    ]
    from analysis.registration_generalization import _stated

    points = np.vstack([r.positions for r in records])
    config = CadConfig(deviation_m=1e-3)
    model = cad_model(organ, config, seed=seed)
    # What the benchmark states of a deviating model: its RMS error along
    # the normals over the organ, and its wavelengths.
    stated = _stated(organ, model, config)
    cad = SurfaceModel(model)

    def registered(error):
        result = register(cad, records, cad_error=error)
        return result.uncertainty, registration_rms(result.transform, PAPER_X_CR, points)

    right, achieved = registered(stated)
    assert right.residual_correlation > 0.5
    # No reason of the statement's (its bound may still be near the limit:
    # seed 3's bootstrap quantile is 1.18 mm, its linearized bound 0.96).
    assert not any("more than stated" in r or "correlate (" in r for r in right.reasons)
    assert achieved < right.rms_bound_m
    under, achieved = registered(dataclasses.replace(stated, rms_m=stated.rms_m / 3))
    assert any("more than stated" in r for r in under.reasons)
    assert under.rms_bound_m < 0.6 * right.rms_bound_m


def test_a_bad_limit_on_the_stated_error_is_named():
    with pytest.raises(ValueError, match="max_smooth_to_stated"):
        TrustLimits(max_smooth_to_stated=0).validate()


def test_the_cad_error_floor_is_zero_for_an_exact_model_and_grows_with_the_deviation():
    """The benchmark's floor of a CAD model's error (a rigid fit of the true
    surface under the ROI to the deviating model, from the true pose)."""
    from analysis.registration_generalization import model_error_floor

    assert model_error_floor("bean", 0, 0.0) == 0.0
    small, large = model_error_floor("bean", 0, 0.3), model_error_floor("bean", 0, 1.0)
    assert 0.01 < small < large


def test_the_stated_error_floor_rises_with_the_touches_scatter():
    """The stated-error floor (a generalized fit of a grid of the true surface
    to the deviating model, the error stated) is what the statement allows
    exact touches; a session's touches scatter, and on the same grid white
    noise along the normals can only cost accuracy there (the paper's
    0.3 mm, three seeded draws)."""
    from analysis.registration_generalization import stated_error_floor

    assert stated_error_floor("bean", 0, 0.0, 0.3e-3) == 0.0
    exact = stated_error_floor("bean", 0, 0.3, 0.0, n=8)
    noisy = stated_error_floor("bean", 0, 0.3, 0.3e-3, draws=3, n=8)
    assert 0.01 < exact < noisy


def test_the_benchmark_names_an_organ_it_cannot_load_first(tmp_path, monkeypatch, capsys):
    """A benchmark organ whose mesh is not where its scenario says (the shared
    data absent) is a clear error up front, not minutes of failed sessions."""
    import analysis.registration_generalization as gen

    scenarios = tmp_path / "organs.yaml"
    scenarios.write_text(
        'missing_liver:\n  organ:\n    generator: ""\n    mesh_file: nowhere/liver.obj\n'
    )
    monkeypatch.setattr(gen, "SCENARIOS_FILE", str(scenarios))
    out = tmp_path / "out"
    assert gen.main(["--scenarios", "missing_liver", "--seeds", "1", "--out", str(out)]) == 2
    message = capsys.readouterr().err
    assert "missing_liver" in message and "mesh_file" in message and "does not exist" in message
    assert "--scenarios" in message
    assert not out.exists()


def test_an_earlier_runs_stated_error_floors_fill_only_the_same_runs_without_them():
    from analysis.registration_generalization import take_floors

    def run(seed, deviation, floor=None, kind="robust"):
        return dict(
            organ="bean",
            noise="paper",
            seed=seed,
            registration=kind,
            cad_deviation_mm=deviation,
            gls_floor_mm=floor,
            gls_noisy_floor_mm=None if floor is None else 2 * floor,
        )

    earlier = [run(0, 0.3, 0.5), run(1, 0.3, 0.7), run(0, 1.0, 1.5, "robust_unstated")]
    rows = [run(0, 0.3), run(1, 0.3, 0.9), run(2, 0.3), run(0, 1.0, kind="robust")]
    assert take_floors(rows, earlier) == 1
    assert rows[0]["gls_floor_mm"] == 0.5 and rows[0]["gls_noisy_floor_mm"] == 1.0
    assert rows[1]["gls_floor_mm"] == 0.9  # its own kept
    assert rows[2]["gls_floor_mm"] is None  # no such earlier run
    assert rows[3]["gls_floor_mm"] is None  # another registration's


def _benchmark_row(kind, deviation, floor=None, seed=0):
    return dict(
        organ="bean",
        noise="none",
        seed=seed,
        registration=kind,
        cad_deviation_mm=deviation,
        rms_mm=0.1,
        floor_mm=0.1,
        bound_mm=0.2,
        trusted=True,
        gls_floor_mm=floor,
        gls_noisy_floor_mm=floor,
    )


def _registered_again(task):
    """The rows a log gives, without registering (module level: the
    benchmark's workers take it by name)."""
    return [_benchmark_row("robust", 0.0), _benchmark_row("robust", 0.3, seed=task[2])]


def _session(task):
    return [_benchmark_row("session", 0.0), *_registered_again(task)]


def test_a_run_from_logs_keeps_its_sessions_and_says_where_its_floors_came_from(
    tmp_path, monkeypatch
):
    """--from-logs reads the sessions' rows, not rewrites them, and its header
    says so; --floors-from adds the earlier run's floors, with or without it."""
    import analysis.registration_generalization as gen

    monkeypatch.setattr(gen, "one_session", _session)
    monkeypatch.setattr(gen, "reregister_log", _registered_again)
    monkeypatch.setattr(gen, "add_model_floors", lambda rows: rows)
    logs, earlier = tmp_path / "logs", tmp_path / "earlier.csv"
    logs.mkdir()
    sessions = logs / "sessions.csv"
    gen._write_csv(str(sessions), [_benchmark_row("session", 0.0)])
    before = sessions.read_text()
    gen._write_csv(str(earlier), [_benchmark_row("robust", 0.3, floor=0.7)])
    common = ["--scenarios", "bean", "--noises", "none", "--seeds", "1", "--workers", "1"]
    for floors in ([], ["--floors-from", str(earlier)]):
        out = tmp_path / f"out{len(floors)}"
        gen.main([*common, "--from-logs", str(logs), "--out", str(out), *floors])
        header = (out / "generalization.md").read_text().splitlines()[0]
        assert "registered again" in header
        assert ("stated-error floors of 1 runs" in header) == bool(floors)
        assert sessions.read_text() == before
        rows = list(csv.DictReader(open(out / "generalization.csv")))
        stated = [r for r in rows if r["cad_deviation_mm"] == "0.3"]
        assert [r["gls_floor_mm"] for r in stated] == (["0.7"] if floors else [""])
    # Fresh sessions with an earlier run's floors: the sessions' header, and the floors.
    out = tmp_path / "fresh"
    gen.main(
        [
            *common,
            "--logs",
            str(tmp_path / "new"),
            "--out",
            str(out),
            "--floors-from",
            str(earlier),
        ]
    )
    header = (out / "generalization.md").read_text().splitlines()[0]
    assert "sessions in" in header and "stated-error floors of 1 runs" in header


def test_the_coverage_table_counts_the_runs_within_their_bounds():
    """``analysis.registration_coverage``: each row's true RMS against its
    linearized and its reported bound, the trusted runs above the limit."""
    from analysis.registration_coverage import summarize

    def row(rms, linear, bound, trusted, noise="stated"):
        return {
            "organ": "bean",
            "noise_mm": 0.1,
            "condition": "full ROI",
            "touches": 20,
            "noise": noise,
            "rms_mm": rms,
            "floor_mm": 0.5,
            "linear_bound_mm": linear,
            "bound_mm": bound,
            "trusted": trusted,
        }

    rows = [
        row(0.4, 0.5, 0.6, True),
        row(0.7, 0.5, 0.8, True),
        row(1.2, 0.9, 1.1, True),
        row(2.0, 1.5, 2.5, False),
        {**row(0, 0, 0, False), "rms_mm": None, "error": "too few probes"},
        row(0.3, 0.2, 0.4, True, noise="estimated"),
    ]
    lines = summarize(rows, 1.0).splitlines()
    assert len(lines) == 4  # a header, its rule, one line per noise statement
    # With a second organ, the lines over all organs follow.
    other = [{**r, "organ": "ellipsoid_r15"} for r in rows]
    pooled = summarize(rows + other, 1.0).splitlines()
    assert len(pooled) == 8 and pooled[6].startswith("| all organs |")
    assert pooled[6].split("|")[5].strip() == "10"
    cells = [c.strip() for c in lines[2].split("|")[1:-1]]
    # runs 5 (one failed); median RMS 0.95; within the linearized bound 1 of
    # 4, within the reported 3 of 4; trusted 3 of 4, one of them above 1 mm.
    assert cells[4:] == ["5", "0.95", "1.90", "0.25", "0.75", "3/4", "1", "1"]
    assert lines[3].split("|")[4].strip() == "estimated"


def test_a_coverage_draw_registers_a_drawn_pose_with_and_without_the_noise_stated():
    """One draw of the coverage study: 20 touches on the central half of the
    nearly flat ellipsoid's ROI (an 18 mm patch of 60 and 90 mm radii) fix
    its in-plane pose so poorly that the flag vouches for neither fit
    (measured: floors 7.6 mm, error 2.4 mm)."""
    from analysis.registration_coverage import CONDITIONS, one_draw

    stated, estimated = one_draw(("ellipsoid_r60", 100, CONDITIONS[1], 0.1e-3))
    assert (stated["noise"], estimated["noise"]) == ("stated", "estimated")
    for r in (stated, estimated):
        assert r["touches"] == 20 and 15 <= r["usable"] <= 20
        assert 0 < r["linear_bound_mm"] <= r["bound_mm"]
        assert 0 < r["rms_mm"] < r["bound_mm"]
        assert r["floor_mm"] > 1.0 and not r["trusted"]


def test_a_benchmark_run_in_parts_is_tabled_whole_and_a_run_in_two_parts_is_refused(
    tmp_path, monkeypatch, capsys
):
    import analysis.registration_generalization as gen

    monkeypatch.setattr(gen, "add_model_floors", lambda rows: rows)

    a, b, c = (tmp_path / f"{k}.csv" for k in "abc")
    gen._write_csv(str(a), [_benchmark_row("robust", 0.0, seed=0)])
    gen._write_csv(str(b), [_benchmark_row("robust", 0.0, seed=1)])
    gen._write_csv(str(c), [_benchmark_row("robust", 0.0, seed=1)])
    rows = gen.join_parts([str(a), str(b)])
    assert [r["seed"] for r in rows] == [0, 1]
    with pytest.raises(ValueError, match=r"seed 1 robust at 0.0 mm is in both .*b.csv and .*c"):
        gen.join_parts([str(a), str(b), str(c)])
    (tmp_path / "empty.csv").write_text("organ,noise,seed\n")
    with pytest.raises(ValueError, match="holds no runs"):
        gen.join_parts([str(a), str(tmp_path / "empty.csv")])
    out = tmp_path / "whole"
    assert gen.main(["--table-from", str(a), str(b), "--out", str(out)]) == 0
    header = (out / "generalization.md").read_text().splitlines()[0]
    assert "(seeds 0-1)" in header and "a.csv, " in header and "b.csv)" in header
    assert len(list(csv.DictReader(open(out / "generalization.csv")))) == 2
    with pytest.raises(SystemExit):
        gen.main(["--table-from", str(b), str(c), "--out", str(tmp_path / "refused")])
    assert "give each run's part once" in capsys.readouterr().err
