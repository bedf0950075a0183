"""The simulated robot as its own process: the hardware interface's other end.

``serve_probe_level`` answers the probe level of the LCM contract
(``systems.lcm_messages``) from the Drake tissue: each target on
``PALPATION_PROBE_TARGET`` is probed by the quasistatic fidelity's prober
(the paper's four steps on posed contact queries, with the scenario's seeded
sensor noise, ``diagrams.station.QuasistaticScenarioProber``) and answered
on ``PALPATION_PROBE_RECORD``; the robot's status goes out on
``PALPATION_ROBOT_STATUS`` at 10 Hz. It is what ``palpate robot-sim`` runs:
the "hardware" a test or a user can start without a robot, in the place of
the lab's bridge to its own.
"""

import sys
import time

import numpy as np

from systems.lcm_messages import (
    HOLD,
    PROBE_RECORD,
    PROBE_TARGET,
    ROBOT_STATUS,
    MessageError,
    hold_t,
    probe_target_t,
    record_message,
    status_message,
    target_from_message,
)

# The robot's status is published at least this often, s.
STATUS_PERIOD_S = 0.1


def serve_probe_level(
    scenario,
    seed=0,
    lcm_url=None,
    max_probes=None,
    idle_timeout_s=None,
    organ_C=None,
    log=None,
):
    """Serve probe targets from the simulated robot until told to stop.

    Args:
        scenario: A ``Scenario`` (its ``hardware.lcm_url`` is the bus unless
            ``lcm_url`` is given).
        seed: The session's seed: the true pose's draw and the sensor noise,
            as ``MakePalpationStation`` with this seed would simulate them.
        lcm_url: The LCM bus, or None for the scenario's.
        max_probes: Stop after answering this many distinct probes (None:
            never).
        idle_timeout_s: Stop after this long without a target (None: never).
        organ_C: The organ mesh, if already made.
        log: A file to report each probe on (None: quiet).

    Returns:
        The number of distinct probes answered.
    """
    from pydrake.lcm import DrakeLcm

    from diagrams.station import QuasistaticScenarioProber, SeededScenario
    from models.scenarios import organ_mesh

    mesh = organ_mesh(scenario) if organ_C is None else organ_C
    scenario = SeededScenario(scenario, seed)
    prober, _, _ = QuasistaticScenarioProber(scenario, mesh)
    # The prober's own noise generator, as its state in a station holds it.
    rng = np.random.default_rng(scenario.sensor.seed)
    lcm = DrakeLcm(lcm_url or scenario.hardware.lcm_url)
    inbox = []
    lcm.Subscribe(PROBE_TARGET, lambda data: inbox.append(data))
    holds = []  # the station's hold commands (a quasistatic probe is over when answered)
    lcm.Subscribe(HOLD, lambda data: holds.append(hold_t.decode(data).reason))
    answered = {}  # probe id -> its record's message (a repeated target gets it again)
    t_start = last_target = time.monotonic()
    last_status = -np.inf
    while max_probes is None or len(answered) < max_probes:
        lcm.HandleSubscriptions(20)
        now = time.monotonic()
        state = "enabled"
        while holds:
            # Nothing moves between probes here: holding is saying so.
            state = "holding"
            if log is not None:
                print(f"robot-sim: told to hold: {holds.pop(0)}", file=log, flush=True)
        if state == "holding" or now - last_status >= STATUS_PERIOD_S:
            lcm.Publish(ROBOT_STATUS, status_message(state, now - t_start).encode())
            last_status = now
        while inbox:
            last_target = time.monotonic()
            try:
                msg = probe_target_t.decode(inbox.pop(0))
                probe_id, target = target_from_message(msg)
            except (MessageError, ValueError) as err:
                if log is not None:
                    print(f"robot-sim: a target left unanswered: {err}", file=log)
                continue
            if probe_id not in answered:
                # Stamped from the station's time of asking, as the
                # station's own prober stamps them.
                record = prober.probe(target, probe_id, rng, msg.utime * 1e-6)
                answered[probe_id] = record_message(record, time.monotonic() - t_start)
                if log is not None:
                    print(f"robot-sim: probe {probe_id} {record.status}", file=log, flush=True)
            lcm.Publish(PROBE_RECORD, answered[probe_id].encode())
        if idle_timeout_s is not None and time.monotonic() - last_target > idle_timeout_s:
            break
    return len(answered)


def main_robot_sim(args):
    """``palpate robot-sim``: serve the scenario's probe level until stopped."""
    from models.scenarios import load_scenario

    scenario = load_scenario(args.scenario)
    print(
        f"robot-sim: {args.scenario} seed {args.seed}, probe level on "
        f"{args.lcm_url or scenario.hardware.lcm_url}",
        file=sys.stderr,
        flush=True,
    )
    n = serve_probe_level(
        scenario,
        seed=args.seed,
        lcm_url=args.lcm_url,
        max_probes=args.max_probes,
        idle_timeout_s=args.idle_timeout,
        log=sys.stderr,
    )
    print(f"robot-sim: {n} probes answered", file=sys.stderr)
    return 0
