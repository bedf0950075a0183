"""The quasistatic prober on an analytic tissue: a tilted half-space, F = k d^2 along n."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from systems.estimation.stiffness import fit_probe_stiffness, fit_stiffness
from systems.procedure import ProbingConfig
from systems.quasistatic import QuasistaticProber

R = 9e-3


class TiltedHalfSpace:
    """Tissue below the plane through p0 with outward normal n: a ball of
    radius R centred at p presses d = R - (p - p0).n into it, F = k d^2 n."""

    def __init__(self, k=1e5, tilt_deg=15.0, p0=(0.0, 0.0, 0.01), fault=None, extent=None):
        a = np.radians(tilt_deg)
        self.n = np.array([np.sin(a), 0.0, np.cos(a)])
        self.p0 = np.asarray(p0, float)
        self.k = k
        self.fault = fault
        self.extent = extent  # tissue only where |x| < extent
        self.queries = 0

    def force(self, p):
        self.queries += 1
        p = np.asarray(p, float)
        if self.extent is not None and abs(p[0]) > self.extent:
            return np.zeros(3)
        d = R - (p - self.p0) @ self.n
        if d <= 0:
            return np.zeros(3)
        if self.fault is not None:
            return np.full(3, np.nan)
        return self.k * d**2 * self.n


def config(**kw):
    return ProbingConfig(safe_height_m=0.05, **kw)


def probe_once(tissue, cfg=None, target=(0.002, 0.001), seed=0, **kw):
    prober = QuasistaticProber(tissue, cfg or config(), R, **kw)
    return prober.probe(np.r_[target, 0.0], 0, np.random.default_rng(seed))


def test_the_four_steps_on_a_tilted_plane_give_the_surface_and_its_stiffness():
    tissue = TiltedHalfSpace()
    rec = probe_once(tissue)
    assert rec.status == "ok", rec.note
    # Step 2: the normal from the force is the plane's normal.
    assert np.degrees(np.arccos(np.clip(rec.normal @ tissue.n, -1, 1))) < 1e-4
    # Step 3: the zero-force contact is on the surface: the 0.5 mN threshold
    # is crossed sqrt(0.5e-3 / k) = 71 um deep, and the onset fit to the
    # re-approach takes that back (to the 10 um knots' interpolation).
    depth = -(rec.contact_point - tissue.p0) @ tissue.n
    assert abs(depth) < 2e-6, depth
    # Step 4: 10 samples 0.3 mm apart along -n.
    steps = np.diff(rec.positions @ rec.normal)
    np.testing.assert_allclose(steps, -0.3e-3, atol=1e-9)
    # The line-fit stiffness is that of k d^2 over those depths.
    d = depth + 0.3e-3 * np.arange(1, 11)
    expected = fit_stiffness(d - depth, tissue.k * d**2).slope_N_per_m
    fit = fit_probe_stiffness(rec.positions, rec.forces, rec.contact_point, rec.normal)
    assert fit.slope_N_per_m == pytest.approx(expected, rel=1e-6)
    # The 0.5 N contact along z was found on posed queries, not by stepping
    # (the re-approach's 10 um knots take about 70 of them).
    assert tissue.queries < 200


def test_off_the_organ_is_no_contact_a_nan_is_a_sensor_fault_a_hard_spot_a_force_limit():
    off = probe_once(TiltedHalfSpace(extent=0.01), target=(0.02, 0.0))
    assert off.status == "no_contact" and "travel limit" in off.note and off.n_samples == 0
    fault = probe_once(TiltedHalfSpace(fault=True))
    assert fault.status == "sensor_fault" and "NaN" in fault.note
    hard = probe_once(TiltedHalfSpace(k=2e6))
    assert hard.status == "force_limit"
    forces = np.linalg.norm(hard.forces, axis=1)
    assert 0 < hard.n_samples < 10 and np.all(forces <= 10.0)  # the samples before the limit


def test_a_noisy_sensor_is_seeded_and_its_touch_stands_out_of_the_noise():
    tissue = TiltedHalfSpace()
    cfg = config(force_noise_N=0.1, position_noise_m=0.3e-3)
    a = probe_once(tissue, cfg, seed=4)
    b = probe_once(tissue, cfg, seed=4)
    c = probe_once(tissue, cfg, seed=5)
    np.testing.assert_array_equal(a.forces, b.forces)
    assert not np.array_equal(a.forces, c.forces)
    # A 3-sample mean passes 4 sigma / sqrt(3) = 0.23 N about sqrt(0.23 / k)
    # = 1.5 mm deep; the touch is the onset fitted to the whole approach,
    # at the surface give or take the noise (the position's 0.3 mm among it).
    depths = []
    for seed in range(20):
        rec = probe_once(tissue, cfg, seed=seed)
        depths.append(-(rec.contact_point - tissue.p0) @ tissue.n)
        # The hold's 25 samples fix the normal to a few degrees.
        assert np.degrees(np.arccos(rec.normal @ tissue.n)) < 5.0
    assert abs(np.mean(depths)) < 0.25e-3
    assert np.max(np.abs(depths)) < 1.2e-3


def test_in_a_diagram_one_probe_per_event_with_the_target_read_each_time():
    tissue = TiltedHalfSpace()
    prober = QuasistaticProber(tissue, config(), R, period=0.05)
    simulator = Simulator(prober)
    context = simulator.get_mutable_context()
    prober.GetInputPort("target").FixValue(context, [0.001, 0.0, 0.0])
    # The handshake: while the first record is not taken in, no probe follows.
    prober.GetInputPort("probes_observed").FixValue(context, [0])
    simulator.AdvanceTo(0.151)
    assert prober.GetOutputPort("probes_done").Eval(context)[0] == 1
    observed = prober.GetInputPort("probes_observed")

    def observe_all(ctx):
        observed.FixValue(ctx, prober.GetOutputPort("probes_done").Eval(ctx))
        return EventStatus.Succeeded()

    simulator.set_monitor(observe_all)
    simulator.AdvanceTo(0.251)
    assert prober.GetOutputPort("probes_done").Eval(context)[0] == 3
    record = prober.GetOutputPort("probe_record").Eval(context)
    assert record.probe_id == 2 and record.status == "ok"
    prober.GetInputPort("target").FixValue(context, [-0.003, 0.002, 0.0])
    simulator.AdvanceTo(0.301)
    record = prober.GetOutputPort("probe_record").Eval(context)
    np.testing.assert_array_equal(record.target[:2], [-0.003, 0.002])


def test_an_unset_safe_height_is_refused():
    with pytest.raises(ValueError, match="safe_height_m is not set"):
        QuasistaticProber(TiltedHalfSpace(), ProbingConfig(), R)


def test_the_graded_knots_read_the_touch_as_fine_ones_do_in_fewer_queries(monkeypatch):
    """The re-approach's force is read through knots 10 um apart for the
    first 0.1 mm under the free point (``_free_from``), then 10 % deeper
    each: the touch as through 10 um knots all the way down, in fewer
    contact queries."""

    graded_depth = QuasistaticProber._FINE_DEPTH

    def probes(cfg, fine, k, seeds):
        # Fine: 10 um knots down to 1 m, all the way.
        monkeypatch.setattr(QuasistaticProber, "_FINE_DEPTH", 1.0 if fine else graded_depth)
        out = []
        for seed in seeds:
            tissue = TiltedHalfSpace(k=k)
            rec = probe_once(tissue, cfg, seed=seed)
            assert rec.status == "ok", rec.note
            out.append((rec.contact_point, tissue.queries))
        return out

    # Without noise, and pressed 3 mm into soft tissue: the same touch to
    # a tenth of a micrometre (measured: 0.1 um).
    graded = probes(config(), False, 3e4, [0])
    fine = probes(config(), True, 3e4, [0])
    assert np.linalg.norm(graded[0][0] - fine[0][0]) < 0.3e-6
    # At the paper's noise the press goes on until the force stands out of
    # the noise: the same touches, bar the few whose stopping sample flips
    # with a 0.01 % change of the force (3 of 40 here), in under half the
    # queries (117 against 268 a probe, measured).
    noisy = config(force_noise_N=0.1, position_noise_m=0.3e-3)
    graded = probes(noisy, False, 1e5, range(12))
    fine = probes(noisy, True, 1e5, range(12))
    differences = [np.linalg.norm(a[0] - b[0]) for a, b in zip(graded, fine, strict=True)]
    assert np.median(differences) < 1e-6, differences
    assert sum(q for _, q in graded) < 0.6 * sum(q for _, q in fine)
