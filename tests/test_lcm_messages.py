"""The LCM message contract: records and targets through the wire and back."""

import filecmp
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from systems.estimation.probe_log import ProbeRecord
from systems.lcm_messages import (
    PROBE_RECORD,
    MessageError,
    probe_record_t,
    probe_target_t,
    record_from_message,
    record_message,
    status_message,
    target_from_message,
    target_message,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TYPES = os.path.join(ROOT, "systems", "lcmtypes")


def record(n=10, status="ok", note=""):
    rng = np.random.default_rng(0)
    return ProbeRecord(
        probe_id=7,
        status=status,
        target=[0.01, -0.02, 0.0],
        contact_point=[0.011, -0.019, 0.0123],
        normal=[0.1, 0.0, 0.995],
        positions=rng.normal(size=(n, 3)) * 1e-3,
        forces=rng.normal(size=(n, 3)),
        times=0.06 * np.arange(1, n + 1),
        probe_radius=0.009,
        note=note,
    )


def same(a, b):
    assert (a.probe_id, a.status, a.note) == (b.probe_id, b.status, b.note)
    for name in ("target", "contact_point", "normal", "positions", "forces", "times"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.probe_radius == b.probe_radius


@pytest.mark.parametrize("n", [10, 0])
def test_a_record_survives_the_wire_to_the_bit(n):
    original = record(n, "ok" if n else "no_contact", "" if n else "no tissue below")
    data = record_message(original, 1.25).encode()
    msg = probe_record_t.decode(data)
    assert msg.utime == 1_250_000
    same(record_from_message(msg), original)


def test_a_target_names_its_probe_and_its_place():
    msg = probe_target_t.decode(target_message(3, [0.012, -0.004], 0.5).encode())
    probe_id, target = target_from_message(msg)
    assert probe_id == 3 and msg.utime == 500_000
    np.testing.assert_array_equal(target, [0.012, -0.004, 0.0])
    bad = target_message(4, [np.nan, 0.0], 0.0)
    with pytest.raises(MessageError, match="probe target 4: its .x, y. .* is not finite"):
        target_from_message(bad)


def test_a_message_that_breaks_the_contract_says_what_is_wrong():
    msg = record_message(record(), 0.0)
    msg.n_samples = 9
    with pytest.raises(MessageError, match="n_samples is 9 but it holds 10 positions"):
        record_from_message(msg)
    msg = record_message(record(), 0.0)
    msg.status = "done"
    with pytest.raises(MessageError, match="status 'done' is not one of ok"):
        record_from_message(msg)
    with pytest.raises(ValueError, match="robot state 'on' is not one of enabled"):
        status_message("on", 0.0)


def test_a_record_goes_over_drakes_lcm_in_process():
    from pydrake.lcm import DrakeLcm, Subscriber

    lcm = DrakeLcm("memq://")
    subscriber = Subscriber(lcm, PROBE_RECORD, probe_record_t)
    original = record()
    lcm.Publish(PROBE_RECORD, record_message(original, 2.0).encode())
    lcm.HandleSubscriptions(0)
    assert subscriber.count == 1
    same(record_from_message(subscriber.message), original)


def test_the_committed_bindings_are_what_lcm_gen_makes_of_the_types(tmp_path):
    venv_gen = os.path.join(os.path.dirname(sys.executable), "lcm-gen")
    lcm_gen = shutil.which("lcm-gen") or (venv_gen if os.path.exists(venv_gen) else None)
    if lcm_gen is None:
        pytest.skip("lcm-gen is not installed (the dev extra's lcm)")
    subprocess.run(
        [lcm_gen, "--python", "--ppath", str(tmp_path), os.path.join(TYPES, "palpation.lcm")],
        check=True,
    )
    made = tmp_path / "palpation"
    names = sorted(os.listdir(made))
    assert names == sorted(
        n for n in os.listdir(os.path.join(TYPES, "palpation")) if n.endswith(".py")
    )
    _, mismatch, errors = filecmp.cmpfiles(made, os.path.join(TYPES, "palpation"), names)
    assert not mismatch and not errors, (
        f"regenerate: lcm-gen --python --ppath systems/lcmtypes systems/lcmtypes/palpation.lcm "
        f"({mismatch or errors} differ)"
    )
