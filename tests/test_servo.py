"""The servo level of the hardware interface: the station's force loop over LCM.

A kinematic robot on an in-process bus (``memq://``, lockstep: it answers
each command within the station's update) presses a flat spring of known
stiffness, so the probe's contact point and slope are known; it also breaks
the link in each way the station must survive. The simulated robot of
``palpate robot-sim --level servo`` runs as a subprocess on a loopback-only
bus, and its session is checked against the in-process dynamic station's.
"""

import dataclasses
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from systems.lcm_messages import (
    HOLD,
    MEASURED_CF,
    MEASURED_CP,
    ROBOT_STATUS,
    SERVO_CP,
    MessageError,
    RobotLinkError,
    cartesian_pose_t,
    hold_t,
    pose_message,
    position_from_message,
    status_message,
    wrench_from_message,
    wrench_message,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
K_TOY = 800.0  # N/m


class SpringRobot:
    """A perfect position servo over a flat spring (the tissue's top at ``top``,
    stiffness ``k``), answering each command on the bus it shares with the
    station; ``fault(n)`` may break the link at the robot's n-th answer."""

    def __init__(self, lcm, start, top, radius, k=K_TOY, fault=None):
        self.lcm, self.p, self.top, self.r, self.k = lcm, np.array(start, float), top, radius, k
        self.fault, self.t, self.echo, self.n = fault, 0.0, 0, 0
        self.holds, self.state, self.reason, self.silent = [], "enabled", "", False
        lcm.Subscribe(SERVO_CP, self._on_setpoint)
        lcm.Subscribe(HOLD, self._on_hold)

    def answer(self, utime_shift=0):
        self.t += 2e-3
        depth = self.r - (self.p[2] - self.top)
        force = np.array([0.0, 0.0, -self.k * depth]) if depth > 0 else np.zeros(3)
        t = self.t + utime_shift
        cp = pose_message(self.p, t, setpoint_utime=self.echo)
        self.lcm.Publish(MEASURED_CP, cp.encode())
        self.lcm.Publish(MEASURED_CF, wrench_message(force, t, setpoint_utime=self.echo).encode())
        self.lcm.Publish(ROBOT_STATUS, status_message(self.state, self.t, self.reason).encode())

    def _on_setpoint(self, data):
        msg = cartesian_pose_t.decode(data)
        self.p, self.echo = np.array(msg.position), msg.utime
        self._step()

    def _on_hold(self, data):
        msg = hold_t.decode(data)
        self.holds.append(msg.reason)
        self.echo = msg.utime
        self._step()

    def _step(self):
        self.n += 1
        if self.fault is not None:
            self.fault(self)
        if not self.silent:
            self.answer()


def spring_station(
    fault=None, k=K_TOY, timeout_s=30.0, targets=((0.0, 0.0), (0.01, 0.005)), meshcat=None
):
    from pydrake.lcm import DrakeLcm

    from diagrams.probing import safe_height
    from diagrams.station import _make_servo
    from models.scenarios import load_scenario, organ_mesh

    scenario = load_scenario("multimodal")
    hardware = dataclasses.replace(
        scenario.hardware, level="servo", clock="lockstep", stale_s=0.2, timeout_s=timeout_s
    )
    scenario = dataclasses.replace(scenario, hardware=hardware)
    mesh = organ_mesh(scenario)
    lcm = DrakeLcm("memq://")
    height, r = safe_height(scenario, mesh), scenario.probe.radius_m
    top = height - r - 5e-3  # the spring's top: 5 mm under the safe height's ball
    station = _make_servo(scenario, mesh, np.array(targets), None, lcm, meshcat=meshcat)
    robot = SpringRobot(lcm, [0.0, 0.0, height], top, r, k=k, fault=fault)
    robot.answer()  # the robot is heard from before the station starts
    return station, robot, top


def run(station, n):
    from diagrams.station import RunPalpation

    logged = []
    records, _, _ = RunPalpation(
        station, n, on_record=lambda record, context: logged.append(context.get_time())
    )
    return records, logged


def test_the_loop_over_the_wire_measures_the_spring_it_presses():
    from systems.estimation.stiffness import fit_probe_stiffness

    station, robot, top = spring_station()
    records, _ = run(station, 2)
    assert [r.status for r in records] == ["ok", "ok"]
    for record in records:
        # The zero-force touch is the spring's top, and the slope its stiffness.
        assert record.contact_point[2] == pytest.approx(top, abs=2e-5)
        np.testing.assert_allclose(record.normal, [0.0, 0.0, 1.0], atol=1e-6)
        fit = fit_probe_stiffness(
            record.positions, record.forces, record.contact_point, record.normal
        )
        assert fit.slope_N_per_m == pytest.approx(K_TOY, rel=0.02)
    stats = station.extra["link"].stats()
    # In lockstep every command is answered before the next goes out.
    assert stats["round_trips"] == stats["updates"] and stats["faults"] == 0
    assert robot.holds == []


def test_in_lockstep_the_stations_own_work_is_not_the_robots_silence():
    # The estimator's work after a probe can take longer than the stale
    # limit (0.2 s here); the robot has answered every command meanwhile.
    from diagrams.station import RunPalpation

    station, robot, _ = spring_station()
    records, _, _ = RunPalpation(station, 2, on_record=lambda record, context: time.sleep(0.5))
    assert [r.status for r in records] == ["ok", "ok"]
    assert station.extra["link"].faults == [] and robot.holds == []


def test_a_lost_command_is_sent_again_and_the_lockstep_goes_on():
    def drop_one(robot):
        robot.silent = robot.n == 150  # this command's datagram is "lost"

    station, robot, _ = spring_station(fault=drop_one)
    records, _ = run(station, 2)
    assert [r.status for r in records] == ["ok", "ok"]
    assert station.extra["link"].faults == [] and robot.holds == []


def test_a_hardware_session_draws_the_probe_where_the_robot_reads_it():
    from diagrams.recording import ROBOT_PROBE_PATH

    class Drawing:
        """What a recording would hold: the probe's transforms and their times."""

        def __init__(self):
            self.objects, self.frames = [], []

        def SetObject(self, path, shape, rgba):
            self.objects.append(path)

        def SetTransform(self, path, X, time_in_recording=None):
            self.frames.append((path, time_in_recording, X.translation().copy()))

    drawing = Drawing()
    station, robot, top = spring_station(targets=((0.0, 0.0),), meshcat=drawing)
    run(station, 1)
    assert drawing.objects == [ROBOT_PROBE_PATH]
    paths, times, points = zip(*drawing.frames, strict=True)
    assert set(paths) == {ROBOT_PROBE_PATH} and len(times) >= 5
    assert np.all(np.diff(times) > 0)  # frames at the simulated time, in order
    # The ball goes down to the spring and presses it by up to the 3 mm of steps.
    lowest = min(p[2] for p in points)
    assert top + robot.r - 3.1e-3 < lowest < top + robot.r


def _silent_after(n):
    def fault(robot):
        robot.silent = robot.n >= n

    return fault


def _reports_fault(n):
    def fault(robot):
        if robot.n >= n:
            robot.state, robot.reason = "fault", "e-stop pressed"

    return fault


def _out_of_order(n):
    def fault(robot):
        if robot.n == n:
            robot.answer()
            robot.answer(utime_shift=-0.5)  # a measurement older than the last
            robot.silent = True
        else:
            robot.silent = False

    return fault


def _garbled(n):
    def fault(robot):
        if robot.n == n:
            robot.lcm.Publish(MEASURED_CF, b"not a wrench")

    return fault


@pytest.mark.parametrize(
    "fault, note, lost",
    [
        (_reports_fault(150), "the robot link: the robot reports a fault: e-stop pressed", True),
        (_out_of_order(150), f"the robot link: {MEASURED_CP} out of order", False),
        (_garbled(150), f"the robot link: a message on {MEASURED_CF} is not a wrench_t", False),
        (_silent_after(150), f"the robot link: no {MEASURED_CP} answering the commands", True),
    ],
    ids=["robot fault", "out of order", "garbled", "silent"],
)
def test_each_fault_on_the_wire_is_held_on_then_flagged(fault, note, lost):
    station, robot, _ = spring_station(fault=fault, timeout_s=0.5)
    t0 = time.monotonic()
    records, logged = run(station, 2)
    assert time.monotonic() - t0 < 60.0
    first = records[0]
    assert first.status == "sensor_fault" and first.note.startswith(note), first.note
    link = station.extra["link"]
    # The robot was told to hold, with the reason, before the probe was flagged.
    t_hold, reason = link.holds[0]
    assert first.note == f"the robot link: {reason}" and t_hold <= logged[0]
    assert robot.holds[0] == reason
    if lost:
        # A link that stays down: the session ends, with its record logged.
        assert station.extra["link_lost"].startswith("the robot link has been down")
        assert len(records) == 1
    else:
        # A one-off: the next probe runs as if nothing had happened.
        assert station.extra["link_lost"] == "" and records[1].status == "ok"


def test_a_wrench_above_the_limit_is_held_on_before_the_probe_is_flagged():
    station, robot, _ = spring_station(k=8000.0, targets=((0.0, 0.0),))
    records, logged = run(station, 1)
    (record,) = records
    assert record.status == "force_limit"
    (t_hold, reason), *_ = station.extra["link"].holds
    assert "passed the 10 N limit" in reason and robot.holds[0] == reason
    assert t_hold <= logged[0]


def test_no_robot_on_the_bus_is_a_clear_error():
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.framework import DiagramBuilder

    from systems.servo import LcmServoInterface

    builder = DiagramBuilder()
    link = builder.AddSystem(LcmServoInterface(DrakeLcm("memq://"), connect_timeout_s=0.2))
    context = link.CreateDefaultContext()
    with pytest.raises(RobotLinkError, match="palpate robot-sim SCENARIO --level servo"):
        link.WaitForRobot(context)


def test_the_pacer_holds_a_loop_to_the_wall_clock_and_does_not_rush_after_a_stall():
    from pydrake.lcm import DrakeLcm

    from systems.servo import RealtimePacer

    pacer = RealtimePacer(DrakeLcm("memq://"), max_lag_s=0.01)
    t0 = time.monotonic()
    for k in range(51):
        pacer.pace(k * 2e-3)
        if k == 25:
            time.sleep(0.06)  # a stall of 30 periods
    wall = time.monotonic() - t0
    # 100 ms of steps and the stall, not caught up by rushing afterwards.
    assert pacer.overruns == 1 and wall >= 0.155
    assert sorted(pacer.lags)[len(pacer.lags) // 2] < 2e-3


def test_the_measured_messages_are_checked_and_turned_into_the_sensors_readings():
    msg = pose_message([0.01, 0.02, 0.03], 1.0)
    np.testing.assert_array_equal(position_from_message(msg), [0.01, 0.02, 0.03])
    msg.quaternion = [0.0, 0.0, 0.0, 1.0]
    with pytest.raises(MessageError, match="the tool is rotated"):
        position_from_message(msg)
    msg.quaternion = [2.0, 0.0, 0.0, 0.0]
    with pytest.raises(MessageError, match="not a unit quaternion"):
        position_from_message(msg)
    msg = wrench_message([0.0, 0.0, -2.0], 1.0, torque=[0.1, 0.0, 0.0])
    # The contract carries the tool's wrench on the tissue; the station's
    # sensors read the tissue's on the tool.
    np.testing.assert_array_equal(wrench_from_message(msg), [-0.1, 0.0, 0.0, 0.0, 0.0, 2.0])
    msg.force = [np.nan, 0.0, 0.0]
    with pytest.raises(MessageError, match="not finite"):
        wrench_from_message(msg)


PROBES = 20


@pytest.fixture(scope="module")
def servo_sessions(tmp_path_factory):
    """The same session through the simulated robot at the servo level, in
    another process, and in the in-process dynamic station."""
    from diagrams.cli import main

    url = f"udpm://239.241.129.94:{20000 + os.getpid() % 20000}?ttl=0"
    base = tmp_path_factory.mktemp("servo")
    robot = subprocess.Popen(
        [sys.executable, "-m", "diagrams.cli", "robot-sim", "multimodal", "--level", "servo"]
        + ["--clock", "lockstep", "--seed", "1", "--lcm-url", url, "--idle-timeout", "5"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        common = ["run", "multimodal", "--probes", str(PROBES), "--seed", "1"]
        common += ["--strategy", "ei"]
        hw = ["--hardware", "--level", "servo", "--clock", "lockstep", "--lcm-url", url]
        html = str(base / "hw" / "recording.html")
        assert main([*common, *hw, "--out", str(base / "hw"), "--meshcat-html", html]) == 0
        assert main([*common, "--out", str(base / "dyn")]) == 0
    finally:
        _, err = robot.communicate(timeout=120)
    assert robot.returncode == 0, err
    summaries = {k: json.loads((base / k / "summary.json").read_text()) for k in ("hw", "dyn")}
    return base, summaries


def test_the_subprocess_robot_at_the_servo_level_gives_the_dynamic_session(servo_sessions):
    from systems.estimation.probe_log import read_probe_log
    from systems.estimation.stiffness import fit_probe_stiffness

    base, summaries = servo_sessions
    hw, dyn = (read_probe_log(base / k / "probes.csv") for k in ("hw", "dyn"))
    assert len(hw) == len(dyn) == PROBES
    for a, b in zip(hw, dyn, strict=True):
        assert (a.probe_id, a.status) == (b.probe_id, b.status)
        # The same plant stepped on the same commands, one process apart.
        np.testing.assert_allclose(a.contact_point, b.contact_point, atol=1e-5)
        np.testing.assert_allclose(a.normal, b.normal, atol=1e-3)
        if a.n_samples:
            ka, kb = (
                fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal)
                for r in (a, b)
            )
            assert ka.slope_N_per_m == pytest.approx(kb.slope_N_per_m, rel=0.01)
    s_hw, s_dyn = summaries["hw"], summaries["dyn"]
    assert s_hw["fidelity"] == "hardware" and s_hw["hardware"]["level"] == "servo"
    link = s_hw["hardware"]["link"]
    # Every command answered, but for a few holds after a wrench limit that
    # the robot took two to a step (the station does not wait on those).
    assert link["faults"] == 0 and link["updates"] > 1000
    assert link["updates"] - 20 <= link["round_trips"] <= link["updates"]
    assert s_hw["hardware"]["link_lost"] is None
    # The recording draws the probe where the robot's readings put it, then
    # the map on the registered organ, as a simulated session's does.
    html = (base / "hw" / "recording.html").read_text()
    assert s_hw["recording_bytes"] == len(html.encode()) > 1_000_000
    assert s_hw["map"]["rmse_N_per_m"] == pytest.approx(s_dyn["map"]["rmse_N_per_m"], rel=0.02)
    assert s_hw["map"]["iou"] == pytest.approx(s_dyn["map"]["iou"], abs=0.02)
    rms_hw, rms_dyn = s_hw["registration_rms_mm"], s_dyn["registration_rms_mm"]
    assert rms_hw == pytest.approx(rms_dyn, abs=0.02)


def test_the_latency_bound_of_the_force_loop_has_its_closed_forms():
    from analysis.bench_servo import stable_gain

    # z - 1 + g: |1 - g| < 1; z^2 - z + g: the roots' product g < 1;
    # z^3 - z^2 + g: the golden ratio's inverse (a root on the unit circle).
    assert stable_gain(0) == pytest.approx(2.0, abs=1e-9)
    assert stable_gain(1) == pytest.approx(1.0, abs=1e-9)
    assert stable_gain(2) == pytest.approx((np.sqrt(5.0) - 1.0) / 2.0, abs=1e-9)
    assert all(stable_gain(d + 1) < stable_gain(d) for d in range(10))


def test_a_scenario_names_its_robot_bus_as_drake_lcm_params():
    from pydrake.common.yaml import yaml_load_typed
    from pydrake.lcm import DrakeLcm

    from models.scenarios import HardwareConfig

    text = """\
lcm: { lcm_url: "memq://", channel_suffix: "_LAB1" }
level: servo
clock: lockstep
"""
    hardware = yaml_load_typed(schema=HardwareConfig, data=text).validate()
    assert (hardware.level, hardware.clock, hardware.stale_limit_s()) == ("servo", "lockstep", 2.0)
    assert DrakeLcm(hardware.lcm).get_lcm_url() == "memq://"
    moved = hardware.with_lcm_url("udpm://239.255.76.67:7668?ttl=0")
    assert (moved.lcm_url, moved.lcm.channel_suffix) == (
        "udpm://239.255.76.67:7668?ttl=0",
        "_LAB1",
    )
    assert HardwareConfig().lcm_url == "udpm://239.255.76.67:7667?ttl=0"  # stays on this machine
    with pytest.raises(ValueError, match="hardware.clock: 'now' is not one of wall, lockstep"):
        dataclasses.replace(hardware, clock="now").validate()
    with pytest.raises(ValueError, match="hardware.stale_s: 0.0 must be positive"):
        dataclasses.replace(hardware, stale_s=0.0).validate()
