"""Sensor faults in the dynamic fidelity (issue 17): each ends as a flagged
record in bounded simulated time, and the next probe runs as usual.

Two targets on the bare tissue of ``silicone_artery``; the fault strikes the
first probe (or the retract after it). The simulated time is bounded by
the probes' own limits (``run_probes``): a fault that hung the sequencer
would leave the second record missing.
"""

import numpy as np
import pytest

from diagrams.probing import MakeProbingDiagram, run_probes
from models.scenarios import LoadScenario
from systems.faults import SensorFault
from systems.procedure import NO_TOUCH_NOTE

TARGETS = [[-0.015, -0.022], [-0.012, -0.018]]


@pytest.fixture(scope="module")
def scenario():
    return LoadScenario("silicone_artery")


def probe_with(scenario, faults):
    probing = MakeProbingDiagram(scenario, TARGETS, faults=faults)
    records, simulator = run_probes(probing, len(TARGETS))
    return records, simulator.get_context().get_time(), probing.config


def test_without_faults_both_probes_are_ok(scenario):
    records, _, _ = probe_with(scenario, [])
    assert [r.status for r in records] == ["ok", "ok"], [r.note for r in records]


def test_a_burst_of_nan_readings_is_a_sensor_fault(scenario):
    records, t, config = probe_with(scenario, [SensorFault("nan", "steps", duration_s=0.02)])
    assert [r.status for r in records] == ["sensor_fault", "ok"], [r.note for r in records]
    assert "NaN" in records[0].note and records[0].n_samples == 0
    assert t < len(TARGETS) * (config.time_limit_s + 2.0)


def test_a_force_spike_past_the_limit_stops_the_probe_and_keeps_its_samples(scenario):
    spike = SensorFault("force_offset", "steps", duration_s=0.05, force_N=(0.0, 0.0, 15.0))
    records, _, config = probe_with(scenario, [spike])
    assert [r.status for r in records] == ["force_limit", "ok"], [r.note for r in records]
    assert f"{config.force_limit_N:g} N limit" in records[0].note
    # The samples before the spike are kept, and are the tissue's own (the
    # force limit keeps a probe's good samples: issue 16's stiffest tissue).
    assert records[0].n_samples < config.n_steps
    assert np.all(np.linalg.norm(records[0].forces, axis=1) < config.force_limit_N)


def test_no_touch_on_the_reapproach_is_no_contact(scenario):
    dead = SensorFault("dead_force", "reapproach", duration_s=np.inf)
    records, _, config = probe_with(scenario, [dead])
    assert records[0].status == "no_contact" and records[0].note == NO_TOUCH_NOTE
    # The fault lasts to the end of its probe: the next probe, with the
    # sensor back, is fine.
    assert records[1].status == "ok", records[1].note


def test_a_short_fault_in_the_retract_is_told_by_the_next_record(scenario):
    burst = SensorFault("nan", "retract", duration_s=0.05)
    records, _, _ = probe_with(scenario, [burst])
    assert [r.status for r in records] == ["ok", "ok"], [r.note for r in records]
    assert "NaN for 0.05" in records[1].note and "in the retract" in records[1].note


def test_a_retract_that_cannot_end_flags_the_next_probe_in_bounded_time(scenario):
    # NaN positions for good: the robot cannot tell it arrived. After the
    # time limit the next probe is recorded as not run, and the session goes on.
    stuck = SensorFault("nan", "retract", duration_s=np.inf)
    records, t, config = probe_with(scenario, [stuck])
    assert records[0].status == "ok"
    assert records[1].status == "sensor_fault", records[1].note
    assert "did not end within" in records[1].note and "not run" in records[1].note
    assert t < len(TARGETS) * (config.time_limit_s + 2.0)
