"""The probe level of the hardware interface: the station against a robot over LCM.

The simulated robot runs as its own process (``palpate robot-sim``) on a
loopback-only bus, as Drake's hardware_sim tests do, and the station's
hardware build must log what the in-process quasistatic station logs on the
same scenario and seed. The faults on the wire are tested against a fake
robot on an in-process bus (``memq://``): each ends as a flagged record in
bounded wall time.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from diagrams.cli import main
from systems.estimation.probe_log import read_probe_log
from systems.lcm_messages import (
    HOLD,
    PROBE_RECORD,
    PROBE_TARGET,
    ROBOT_STATUS,
    hold_t,
    probe_target_t,
    record_message,
    status_message,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIO = "multimodal_noisy"
PROBES = 22


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """The same session through the simulated robot in another process and in process."""
    url = f"udpm://239.241.129.92:{20000 + os.getpid() % 20000}?ttl=0"
    base = tmp_path_factory.mktemp("hardware")
    robot = subprocess.Popen(
        [sys.executable, "-m", "diagrams.cli", "robot-sim", SCENARIO, "--seed", "1"]
        + ["--lcm-url", url, "--max-probes", str(PROBES), "--idle-timeout", "300"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        common = ["run", SCENARIO, "--probes", str(PROBES), "--seed", "1", "--strategy", "ei"]
        t0 = time.perf_counter()
        assert main([*common, "--hardware", "--lcm-url", url, "--out", str(base / "hw")]) == 0
        t1 = time.perf_counter()
        assert main([*common, "--fidelity", "quasistatic", "--out", str(base / "qs")]) == 0
        t2 = time.perf_counter()
    finally:
        _, err = robot.communicate(timeout=120)
    assert robot.returncode == 0, err
    summaries = {k: json.loads((base / k / "summary.json").read_text()) for k in ("hw", "qs")}
    return base, summaries, (t1 - t0, t2 - t1)


def test_the_subprocess_robot_gives_the_in_process_session(sessions):
    base, summaries, _ = sessions
    hw, qs = (read_probe_log(base / k / "probes.csv") for k in ("hw", "qs"))
    assert len(hw) == len(qs) == PROBES
    for a, b in zip(hw, qs, strict=True):
        assert (a.probe_id, a.status, a.note) == (b.probe_id, b.status, b.note)
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.forces, b.forces)
        np.testing.assert_array_equal(a.contact_point, b.contact_point)
        # The robot stamps its samples from the station's time of asking,
        # sent in microseconds.
        np.testing.assert_allclose(a.times, b.times, atol=1e-6)
    s_hw, s_qs = summaries["hw"], summaries["qs"]
    assert s_hw["fidelity"] == "hardware" and s_qs["fidelity"] == "quasistatic"
    assert s_hw["registration_rms_mm"] == pytest.approx(s_qs["registration_rms_mm"], abs=1e-6)
    assert s_hw["map"]["iou"] == pytest.approx(s_qs["map"]["iou"], abs=1e-9)


class Garbled:
    def encode(self):
        return b"not an lcm message"


class FakeRobot:
    """A robot on an in-process bus that answers each target as told."""

    def __init__(self, lcm, answer, status="enabled", fault=""):
        self.lcm, self.answer, self.targets, self.holds = lcm, answer, [], []
        self.status, self.fault = status, fault
        lcm.Subscribe(PROBE_TARGET, self._on_target)
        lcm.Subscribe(HOLD, lambda data: self.holds.append(hold_t.decode(data).reason))
        self.tell()

    def tell(self):
        self.lcm.Publish(ROBOT_STATUS, status_message(self.status, 0.0, self.fault).encode())

    def _on_target(self, data):
        msg = probe_target_t.decode(data)
        self.targets.append(msg.probe_id)
        for reply in self.answer(msg):
            self.lcm.Publish(PROBE_RECORD, reply.encode())


def client(answer, timeout_s=0.5, **robot):
    from pydrake.lcm import DrakeLcm

    from systems.hardware import LcmProbeClient

    lcm = DrakeLcm("memq://")
    c = LcmProbeClient(lcm, timeout_s=timeout_s, connect_timeout_s=timeout_s, probe_radius=9e-3)
    return c, FakeRobot(lcm, answer, **robot)


def good_record(probe_id, n=10):
    from systems.estimation.probe_log import ProbeRecord

    return ProbeRecord(
        probe_id=probe_id,
        status="ok",
        target=[0.0, 0.0, 0.0],
        contact_point=[0.0, 0.0, 0.01],
        normal=[0.0, 0.0, 1.0],
        positions=np.zeros((n, 3)),
        forces=np.ones((n, 3)),
        times=np.arange(n, dtype=float),
        probe_radius=9e-3,
    )


def test_a_robot_that_answers_gives_its_record_and_stale_ones_are_left_out():
    def answer(msg):
        # A late answer to an earlier probe first, then this one's.
        return [record_message(good_record(msg.probe_id - 1), 0.0)] * (msg.probe_id > 0) + [
            record_message(good_record(msg.probe_id), 0.0)
        ]

    c, robot = client(answer)
    for k in range(3):
        record = c.probe(np.array([0.01, 0.0, 0.0]), k)
        assert record.status == "ok" and record.probe_id == k
    assert robot.targets == [0, 1, 2] and robot.holds == []


@pytest.mark.parametrize(
    "fault, status, note",
    [
        ("silent", "timeout", "no record of probe 0 on PALPATION_PROBE_RECORD within 0.5 s"),
        ("absent", "timeout", "no robot enabled on PALPATION_ROBOT_STATUS within 0.5 s"),
        ("malformed", "sensor_fault", "probe record 0: status 'done' is not one of ok"),
        ("garbled", "sensor_fault", "on PALPATION_PROBE_RECORD is not a probe_record_t"),
        ("fault", "sensor_fault", "the robot reports a fault: e-stop pressed"),
    ],
)
def test_each_fault_on_the_wire_ends_as_a_flagged_record_in_bounded_time(fault, status, note):
    def answer(msg):
        if fault in ("silent", "absent"):
            return []
        if fault == "fault":
            robot.status, robot.fault = "fault", "e-stop pressed"
            robot.tell()
            return []
        if fault == "garbled":
            return [Garbled()]
        bad = record_message(good_record(msg.probe_id), 0.0)
        bad.status = "done"
        return [bad]

    c, robot = client(answer, status="holding" if fault == "absent" else "enabled")
    t0 = time.monotonic()
    record = c.probe(np.array([0.01, 0.0, 0.0]), 0)
    assert time.monotonic() - t0 < 5.0
    assert record.status == status and note in record.note
    # The robot was told to hold, with the reason, before the probe was flagged.
    c._lcm.HandleSubscriptions(0)
    assert robot.holds == [record.note]
    assert record.n_samples == 0 and record.probe_radius == 9e-3
