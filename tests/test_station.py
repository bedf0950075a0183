"""The palpation station: the estimator choosing targets for the controlled probe."""

import json

import numpy as np
import pytest

from diagrams.cli import main
from diagrams.station import MakePalpationStation, RunPalpation
from models.scenarios import LoadScenario, scenario_names
from systems.estimation.probe_log import read_probe_log


@pytest.mark.parametrize("name", scenario_names())
def test_every_scenario_smoke_runs_through_the_station(name, tmp_path):
    s = LoadScenario(name)
    log = tmp_path / "probes.csv"
    station = MakePalpationStation(s, seed=1, log_path=str(log))
    seen = []
    records, estimate, _ = RunPalpation(station, 3, on_record=lambda r, c: seen.append(r))
    assert [r.probe_id for r in records] == [0, 1, 2] and len(seen) == 3
    assert all(r.status in ("ok", "force_limit") for r in records), [r.note for r in records]
    # The estimator took every probe in and chose its initial design (the
    # ROI's corners, 40 mm apart: too far for one probe's normal to aim the
    # next, so they are aimed straight down).
    assert len(estimate["records"]) == 3
    design = estimate["planner"].initial[:3]
    np.testing.assert_allclose(estimate["desired"][:3], design, atol=1e-12)
    np.testing.assert_allclose([r.target[:2] for r in records], design, atol=1e-12)
    assert [r.probe_id for r in read_probe_log(log)] == [0, 1, 2]  # written as it went


def test_palpate_run_writes_its_outputs_and_names_bad_scenarios(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "silicone_artery", "--probes", "3", "--out", str(out)]) == 0
    # Issue 17, item 8: fewer probes than the design is said, not silent.
    assert "fewer than the scenario's 19-probe initial design" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["probes"] == 3 and summary["statuses"] == {"ok": 3}
    assert summary["true_parameters"]["x_mm"] == pytest.approx(5.0)
    # Which tetrahedra the tissue was (the default mesher is not deterministic).
    meshes = summary["tissue_meshes"]
    assert set(meshes) == {"organ", "organ_feature0_tube"}
    assert all(len(m["digest"]) == 16 and m["tetrahedra"] > 100 for m in meshes.values())
    assert len(read_probe_log(out / "probes.csv")) == 3
    for figure in ("ground_truth.png", "estimate.png"):
        assert (out / figure).stat().st_size > 10_000
    capsys.readouterr()
    assert main(["run", "no_such_organ", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'no_such_organ'" in err and "silicone_artery" in err
    assert main(["scenarios"]) == 0
    assert "liver_inclusion" in capsys.readouterr().out


@pytest.mark.parametrize("name", scenario_names())
def test_every_scenario_smoke_runs_in_the_quasistatic_fidelity(name, tmp_path):
    s = LoadScenario(name)
    station = MakePalpationStation(s, fidelity="quasistatic", seed=2, log_path=tmp_path / "p.csv")
    records, estimate, _ = RunPalpation(station, 4)
    assert [r.probe_id for r in records] == [0, 1, 2, 3]
    assert all(r.status in ("ok", "force_limit") for r in records), [r.note for r in records]
    assert len(estimate["records"]) == 4 and len(read_probe_log(tmp_path / "p.csv")) == 4


def test_quasistatic_silicone_artery_with_the_paper_budget_registers_and_finds_the_artery(
    tmp_path,
):
    out = tmp_path / "run"
    assert main(["run", "silicone_artery", "--fidelity", "quasistatic", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["probes"] == 119 and summary["registration_error"] is None
    # The default strategy, lse: 0.04 mm and IoU 0.99 in the strategy sweep
    # (seed 0; with the paper's EI, 0.24 mm and 0.88 when the bound was set);
    # the paper's depth model d = F / c gave 2.1 mm on such a log.
    assert summary["registration_rms_mm"] <= 0.5
    assert summary["map"]["iou"] >= 0.75
    # Aimed by the registered CAD normal, the ball touches where the strategy chose.
    assert summary["aiming_miss_mm"]["median"] < 1.0
    assert (out / "registration.png").stat().st_size > 20_000


def test_the_estimator_state_is_reproducible_from_the_seed(tmp_path):
    s = LoadScenario("multimodal_noisy")  # the sensor noise is seeded too
    runs = []
    for seed in (4, 4, 5):
        station = MakePalpationStation(s, fidelity="quasistatic", seed=seed)
        records, estimate, _ = RunPalpation(station, 24)
        runs.append((records, estimate))
    (ra, ea), (rb, eb), (rc, ec) = runs
    for a, b in zip(ra, rb, strict=True):
        np.testing.assert_array_equal(a.forces, b.forces)
        np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(ea["registration"].transform, eb["registration"].transform)
    np.testing.assert_array_equal(ea["planner"].gp.y_train_, eb["planner"].gp.y_train_)
    # Another seed: another choice after the initial design.
    assert not np.array_equal(ea["desired"][20:], ec["desired"][20:])


def test_the_meshcat_recording_loads_in_headless_chromium_and_shows_the_scene(tmp_path):
    from matplotlib.image import imread

    from diagrams.recording import find_chromium, screenshot

    if find_chromium() is None:
        pytest.skip("no chromium: ./run-tests.sh installs Debian's chromium")
    out = tmp_path / "run"
    html = tmp_path / "recording.html"
    args = ["run", "silicone_artery", "--fidelity", "quasistatic", "--probes", "25"]
    assert main([*args, "--out", str(out), "--meshcat-html", str(html)]) == 0
    text = html.read_text()
    assert "<html" in text and len(text) > 1_000_000  # self-contained: the viewer inlined
    # Opening: the robot and the organ (skin tone: red over blue) on the
    # gray gradient. Last frame: the map (viridis: blue over green over red
    # at the soft end) on the registered CAD organ, drawn gray off the ROI.
    start = imread(screenshot(html, tmp_path / "start.png", wait_ms=300))[..., :3]
    end = imread(screenshot(html, tmp_path / "end.png", wait_ms=2000, at_end=True))[..., :3]
    for image in (start, end):
        assert len(np.unique((image * 255).astype(int).reshape(-1, 3), axis=0)) > 500

    def map_pixels(image):
        r, g, b = np.moveaxis(image, 2, 0)
        return ((b > g + 0.1) & (b > r)).mean()

    r, g, b = np.moveaxis(start, 2, 0)
    assert (r > b + 0.1).mean() > 0.01, "no organ in the opening frame"
    assert map_pixels(start) < 1e-4  # the map is not shown before the end
    assert map_pixels(end) > 1e-3, "no stiffness map in the last frame"


def test_two_simulators_on_one_diagram_log_the_same_records():
    # The records, the sensor's noise and the estimate live in the Context:
    # a second simulation of the same diagram starts afresh and repeats the first.
    s = LoadScenario("multimodal_noisy")
    station = MakePalpationStation(s, fidelity="quasistatic", seed=3)
    first, estimate_a, _ = RunPalpation(station, 12)
    second, estimate_b, _ = RunPalpation(station, 12)
    assert [r.probe_id for r in second] == list(range(12))
    for a, b in zip(first, second, strict=True):
        assert a.status == b.status
        np.testing.assert_array_equal(a.forces, b.forces)
        np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(
        estimate_a["registration"].transform, estimate_b["registration"].transform
    )


def test_the_station_exports_its_signals_by_subsystem():
    s = LoadScenario("silicone_artery")
    for fidelity in ("dynamic", "quasistatic"):
        diagram = MakePalpationStation(s, fidelity=fidelity).diagram
        names = {diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())}
        assert {
            "prober.probes_done",
            "prober.probe_record",
            "estimator.target",
            "estimator.X_CR",
            "estimator.probes_observed",
            "logger.records",
        } <= names, names


def test_the_prober_waits_for_the_estimator_to_take_in_each_record():
    # A slow estimator (a period longer than a quasistatic probe): without the
    # handshake two records would finish between its updates and one be lost.
    from diagrams.station import MakeProbingStation
    from systems.estimation.domain import RegionOfInterest
    from systems.estimator import PalpationEstimator

    s = LoadScenario("silicone_artery")
    estimator = PalpationEstimator(RegionOfInterest(s.roi_xy_m), period=0.12)
    station = MakeProbingStation(s, estimator, fidelity="quasistatic")
    records, estimate, simulator = RunPalpation(station, 6)
    assert len(records) == 6 and estimate["seen"] == 6
    assert [r.probe_id for r in estimate["records"]] == list(range(6))
    # Each probe waited for the estimator's next update.
    assert simulator.get_context().get_time() >= 6 * 0.12 - 1e-9


def _non_loopback_ipv4():
    """An IPv4 address of this machine that is not loopback, or None."""
    import socket

    found = set()
    try:
        found |= {i[4][0] for i in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)}
    except OSError:
        pass
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("10.255.255.255", 1))  # no packet is sent: it picks the route's address
        found.add(s.getsockname()[0])
    except OSError:
        pass
    finally:
        s.close()
    return next((ip for ip in sorted(found) if not ip.startswith("127.")), None)


def test_meshcat_listens_on_this_machine_only():
    import socket

    from diagrams.recording import make_meshcat

    ip = _non_loopback_ipv4()
    if ip is None:
        pytest.skip("this machine has no non-loopback IPv4 address to try")
    meshcat = make_meshcat()
    port = meshcat.port()
    with socket.create_connection(("127.0.0.1", port), timeout=2):
        pass
    with pytest.raises(OSError):
        socket.create_connection((ip, port), timeout=2).close()
    assert "127.0.0.1" in meshcat.web_url()
