"""The station's LCM message contract, and its messages to and from the toolkit's records.

The types are in ``systems/lcmtypes/palpation.lcm`` (Python bindings made by
``lcm-gen`` beside it); the README's "The hardware interface" documents the
channels, fields, units, rates and timeouts. This module holds the channel
names and the conversions, without Drake, so a bridge to a robot can use them
as they are. A message from the robot is checked before it becomes a record:
a malformed one is a ``MessageError`` that says what is wrong, which the
station turns into a flagged record instead of a crash.

SI units throughout, as inside the toolkit; utime in microseconds.
"""

import numpy as np

from systems.estimation.probe_log import STATUSES, ProbeRecord
from systems.lcmtypes.palpation import (
    cartesian_pose_t,
    hold_t,
    probe_record_t,
    probe_target_t,
    robot_status_t,
    wrench_t,
)

# The channels, by level (README: "The hardware interface").
PROBE_TARGET = "PALPATION_PROBE_TARGET"  # station -> robot, probe level
PROBE_RECORD = "PALPATION_PROBE_RECORD"  # robot -> station, probe level
SERVO_CP = "PALPATION_SERVO_CP"  # station -> robot, servo level (setpoint)
MEASURED_CP = "PALPATION_MEASURED_CP"  # robot -> station, servo level (pose)
MEASURED_CF = "PALPATION_MEASURED_CF"  # robot -> station, servo level (wrench)
ROBOT_STATUS = "PALPATION_ROBOT_STATUS"  # robot -> station, both levels
HOLD = "PALPATION_HOLD"  # station -> robot, both levels: stop and hold

# The robot's states in robot_status_t.state.
ROBOT_STATES = ("enabled", "holding", "fault")

__all__ = [
    "HOLD",
    "MEASURED_CF",
    "MEASURED_CP",
    "PROBE_RECORD",
    "PROBE_TARGET",
    "ROBOT_STATES",
    "ROBOT_STATUS",
    "SERVO_CP",
    "MessageError",
    "RobotLinkError",
    "cartesian_pose_t",
    "hold_message",
    "hold_t",
    "pose_message",
    "position_from_message",
    "probe_record_t",
    "probe_target_t",
    "record_from_message",
    "record_message",
    "robot_status_t",
    "status_message",
    "target_from_message",
    "target_message",
    "wrench_from_message",
    "wrench_message",
    "wrench_t",
]


class MessageError(ValueError):
    """A message from the robot that breaks the contract (what is wrong, in words)."""


class RobotLinkError(RuntimeError):
    """The robot cannot be reached at all (nothing heard within the connect timeout)."""


def _utime(time_s):
    return int(round(float(time_s) * 1e6))


def target_message(probe_id, target, time_s):
    """The probe_target_t asking for probe ``probe_id`` at ``target`` ((x, y) or
    (x, y, z) in R, m) at the station's time ``time_s``."""
    msg = probe_target_t()
    msg.utime = _utime(time_s)
    msg.probe_id = int(probe_id)
    xy = np.asarray(target, dtype=float).reshape(-1)[:2]
    msg.target = [float(xy[0]), float(xy[1]), 0.0]
    return msg


def target_from_message(msg):
    """(probe_id, target (3,) in R, m) of a probe_target_t."""
    target = np.asarray(msg.target, dtype=float)
    if not np.all(np.isfinite(target[:2])):
        raise MessageError(f"probe target {msg.probe_id}: its (x, y) {target[:2]} is not finite")
    return int(msg.probe_id), target


def record_message(record, time_s):
    """The probe_record_t of a ``ProbeRecord`` at the robot's time ``time_s``."""
    msg = probe_record_t()
    msg.utime = _utime(time_s)
    msg.probe_id = int(record.probe_id)
    msg.status = record.status
    msg.note = record.note
    msg.target = [float(v) for v in record.target]
    msg.contact_point = [float(v) for v in record.contact_point]
    msg.normal = [float(v) for v in record.normal]
    msg.probe_radius = float(record.probe_radius)
    msg.n_samples = int(record.n_samples)
    msg.positions = np.asarray(record.positions, dtype=float).tolist()
    msg.forces = np.asarray(record.forces, dtype=float).tolist()
    msg.times = np.asarray(record.times, dtype=float).tolist()
    return msg


def record_from_message(msg):
    """The ``ProbeRecord`` a probe_record_t carries.

    Raises:
        MessageError: for a status outside the contract, or samples whose
            counts disagree (the message says what it holds and what it
            should).
    """
    pid = int(msg.probe_id)
    if msg.status not in STATUSES:
        raise MessageError(
            f"probe record {pid}: status {msg.status!r} is not one of {', '.join(STATUSES)}"
        )
    n = int(msg.n_samples)
    sizes = {"positions": len(msg.positions), "forces": len(msg.forces), "times": len(msg.times)}
    if n < 0 or any(size != n for size in sizes.values()):
        raise MessageError(
            f"probe record {pid}: n_samples is {n} but it holds "
            + ", ".join(f"{size} {name}" for name, size in sizes.items())
        )
    return ProbeRecord(
        probe_id=pid,
        status=msg.status,
        target=msg.target,
        contact_point=msg.contact_point,
        normal=msg.normal,
        positions=np.asarray(msg.positions, dtype=float).reshape(-1, 3),
        forces=np.asarray(msg.forces, dtype=float).reshape(-1, 3),
        times=msg.times,
        probe_radius=msg.probe_radius,
        note=msg.note,
    )


def pose_message(position, time_s, quaternion=(1.0, 0.0, 0.0, 0.0), setpoint_utime=0):
    """A cartesian_pose_t (servo_cp or measured_cp): the tool frame's origin in the
    base, m, and its orientation (w, x, y, z); a measured_cp's ``setpoint_utime``
    is that of the last servo_cp the robot had taken."""
    msg = cartesian_pose_t()
    msg.utime = _utime(time_s)
    msg.setpoint_utime = int(setpoint_utime)
    msg.position = [float(v) for v in np.asarray(position, dtype=float).reshape(3)]
    msg.quaternion = [float(v) for v in np.asarray(quaternion, dtype=float).reshape(4)]
    return msg


def wrench_message(force, time_s, torque=(0.0, 0.0, 0.0), setpoint_utime=0):
    """A wrench_t (measured_cf): the force, N, and torque, N m, the tool applies to
    the tissue, in the base frame, about the ball's centre."""
    msg = wrench_t()
    msg.utime = _utime(time_s)
    msg.setpoint_utime = int(setpoint_utime)
    msg.force = [float(v) for v in np.asarray(force, dtype=float).reshape(3)]
    msg.torque = [float(v) for v in np.asarray(torque, dtype=float).reshape(3)]
    return msg


def position_from_message(msg, channel=MEASURED_CP):
    """The tool's position (3,), m, of a cartesian_pose_t.

    Raises:
        MessageError: for a position that is not finite, or an orientation
            that is not a unit quaternion (the robot only translates the
            probe: its tool frame keeps the base's axes within 1e-3).
    """
    p = np.asarray(msg.position, dtype=float)
    q = np.asarray(msg.quaternion, dtype=float)
    if not np.all(np.isfinite(p)):
        raise MessageError(f"{channel}: the position {p} is not finite")
    if not (np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-6):
        raise MessageError(f"{channel}: the quaternion {q} is not a unit quaternion (w x y z)")
    if abs(abs(q[0]) - 1.0) > 1e-3:
        raise MessageError(
            f"{channel}: the tool is rotated (quaternion {q}); the station's probe keeps "
            "the base's axes: send the pose of a frame at the ball's centre with them"
        )
    return p


def wrench_from_message(msg, channel=MEASURED_CF):
    """The tissue's wrench on the tool (6: torque, force; N m, N), as the
    station's sequencer and force controller read it, of a wrench_t (which
    carries the tool's on the tissue).

    Raises:
        MessageError: for a force or torque that is not finite.
    """
    w = np.concatenate([np.asarray(msg.torque, dtype=float), np.asarray(msg.force, dtype=float)])
    if not np.all(np.isfinite(w)):
        raise MessageError(f"{channel}: the wrench (torque, force) {w} is not finite")
    return -w


def status_message(state, time_s, fault=""):
    """A robot_status_t: ``state`` one of ``ROBOT_STATES``, the reason if a fault."""
    if state not in ROBOT_STATES:
        raise ValueError(f"robot state {state!r} is not one of {', '.join(ROBOT_STATES)}")
    msg = robot_status_t()
    msg.utime = _utime(time_s)
    msg.state = state
    msg.fault = fault
    return msg


def hold_message(reason, time_s):
    """A hold_t: stop and hold, and why."""
    msg = hold_t()
    msg.utime = _utime(time_s)
    msg.reason = str(reason)
    return msg
