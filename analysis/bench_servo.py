"""The servo level on this machine: loop rate, round-trip latency and jitter, and the probe cycle.

Three measurements, each printed as measured:

1. The wire at the wall clock: the station's ``LcmServoInterface`` at the
   control period (500 Hz) against a kinematic robot in another process
   (a perfect servo over a flat spring, streaming its measurements in wall
   time, as a real robot's bridge does) on a loopback-only LCM bus. Loop
   rate achieved, the update interval's jitter, the lag behind the wall
   clock, overruns, and the round-trip latency of a setpoint (sent, taken
   by the robot, echoed in its next measurement, read by the station).
2. Drake's plant as a wall-clock robot (``palpate robot-sim --level servo
   --clock wall``'s loop, in process, free space and contact): the
   realtime factor it reaches, which says whether the simulated robot can
   stand in for a real one in wall time here (lockstep is its clock when it
   cannot).
3. The probe cycle: the same targets through the simulated robot in
   another process at the servo level (lockstep) and through the
   in-process dynamic station: wall time per probe, and the records'
   agreement.

Then what latency the servo level needs: the force loop is an admittance
(``systems.control``), an integrator with gain Kf k h per period on tissue
of stiffness k; with a round trip of d periods it is stable while
Kf k h < g_max(d), the largest gain for which z^(d+1) - z^d + g has its
roots inside the unit circle. The stiffest tissue the loop holds is
printed against the delay.

    python -m analysis.bench_servo [--seconds 10] [--probes 3] [--out FILE]
    python -m analysis.bench_servo --spring-robot URL   (the robot's process)
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PERIOD_S = 2e-3
FORCE_GAIN = 0.05  # systems.control.HybridForceController's default, m/(s N)


def spring_robot(url, seconds_idle=3.0, k=800.0, top=0.0, radius=9e-3):
    """The kinematic robot's process: stream the measured pose and wrench at
    the control period in wall time, taking the newest setpoint each period."""
    from pydrake.lcm import DrakeLcm

    from systems.lcm_messages import (
        MEASURED_CF,
        MEASURED_CP,
        ROBOT_STATUS,
        SERVO_CP,
        cartesian_pose_t,
        pose_message,
        status_message,
        wrench_message,
    )
    from systems.servo import RealtimePacer

    lcm = DrakeLcm(url)
    inbox = []
    lcm.Subscribe(SERVO_CP, inbox.append)
    pacer = RealtimePacer(lcm)
    p, echo = np.array([0.0, 0.0, top + radius + 5e-3]), 0
    t, last = 0.0, time.monotonic()
    while time.monotonic() - last < seconds_idle:
        pacer.pace(t)
        for data in inbox:
            msg = cartesian_pose_t.decode(data)
            if msg.utime > echo:
                p, echo = np.array(msg.position), msg.utime
                last = time.monotonic()
        inbox.clear()
        depth = radius - (p[2] - top)
        force = np.array([0.0, 0.0, -k * max(depth, 0.0)])
        lcm.Publish(MEASURED_CP, pose_message(p, t, setpoint_utime=echo).encode())
        lcm.Publish(MEASURED_CF, wrench_message(force, t, setpoint_utime=echo).encode())
        if round(t / PERIOD_S) % 50 == 0:
            lcm.Publish(ROBOT_STATUS, status_message("enabled", t).encode())
        t += PERIOD_S
    print(json.dumps({"overruns": pacer.overruns}), flush=True)


def bench_wire(seconds, url):
    """Measurement 1: the station's interface against the kinematic robot."""
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, ConstantVectorSource, Sine

    from systems.servo import LcmServoInterface

    robot = subprocess.Popen(
        [sys.executable, "-m", "analysis.bench_servo", "--spring-robot", url],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        builder = DiagramBuilder()
        link = builder.AddSystem(
            LcmServoInterface(DrakeLcm(url), PERIOD_S, stale_s=0.05, clock="wall")
        )
        # A 1 Hz setpoint wave of 2 mm about 2 mm above the spring's touch:
        # free, then touching (the velocity half of the port is unused).
        wave = builder.AddSystem(Sine(np.full(6, 2e-3), np.full(6, 2 * np.pi), np.zeros(6)))
        centre = builder.AddSystem(ConstantVectorSource(np.r_[0.0, 0.0, 9e-3 + 2e-3, 0, 0, 0]))
        adder = builder.AddSystem(Adder(2, 6))
        builder.Connect(wave.get_output_port(0), adder.get_input_port(0))
        builder.Connect(centre.get_output_port(), adder.get_input_port(1))
        builder.Connect(adder.get_output_port(), link.GetInputPort("desired_state"))
        diagram = builder.Build()
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        link.WaitForRobot(link.GetMyMutableContextFromRoot(context))
        simulator.Initialize()
        simulator.AdvanceTo(seconds)
        stats = link.stats()
    finally:
        out, _ = robot.communicate(timeout=60)
    stats["robot_overruns"] = json.loads(out.strip().splitlines()[-1])["overruns"]
    return stats


def bench_plant_realtime(scenario_name, seconds):
    """Measurement 2: how fast Drake's plant steps as a servo robot, in
    free space and pressing the tissue (no pacing: as fast as it goes)."""
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator

    from diagrams.robot_sim import MakeServoRobot
    from diagrams.station import SeededScenario
    from models.scenarios import load_scenario, organ_mesh

    scenario = SeededScenario(load_scenario(scenario_name), 0)
    mesh = organ_mesh(scenario)
    out = {}
    for name, drop in (("free space", 0.0), ("pressing", None)):
        lcm = DrakeLcm("memq://")
        sim_robot = MakeServoRobot(scenario, mesh, lcm, clock="lockstep")
        start = sim_robot.start
        if drop is None:
            # Pressed 1 mm into the tissue under the start.
            from models.features import top_surface
            from models.scenarios import X_WC

            mesh_W = mesh.copy().apply_transform(X_WC(scenario))
            point, _ = top_surface(mesh_W, start[None, :2])
            drop = start[2] - (point[0, 2] + scenario.probe.radius_m - 1e-3)
        target = start - np.array([0.0, 0.0, drop])
        simulator = Simulator(sim_robot.diagram)
        context = simulator.get_mutable_context()
        sim_robot.SetStart(context, target)
        # Lockstep without a station: the bridge would wait; answer it with
        # a hold each step (the robot holds where it is).
        from systems.lcm_messages import HOLD, hold_message

        steps = int(round(seconds / PERIOD_S))
        simulator.Initialize()
        t0 = time.perf_counter()
        for k in range(1, steps + 1):
            lcm.Publish(HOLD, hold_message("bench", k * PERIOD_S).encode())
            simulator.AdvanceTo(k * PERIOD_S)
        wall = time.perf_counter() - t0
        out[name] = {
            "simulated_s": steps * PERIOD_S,
            "wall_s": wall,
            "realtime_factor": steps * PERIOD_S / wall,
        }
    return out


def bench_probe_cycle(scenario_name, n_probes, url):
    """Measurement 3: the same targets, servo level (lockstep, the simulated
    robot in another process) against the in-process dynamic station."""
    import dataclasses

    from pydrake.lcm import DrakeLcm

    from diagrams.station import MakeProbingStation, RunPalpation, SeededScenario, _make_servo
    from models.scenarios import load_scenario, organ_mesh
    from systems.estimation.domain import RegionOfInterest
    from systems.estimation.stiffness import fit_probe_stiffness

    scenario = SeededScenario(load_scenario(scenario_name), 0)
    hardware = dataclasses.replace(scenario.hardware, level="servo", clock="lockstep")
    scenario = dataclasses.replace(scenario, hardware=hardware)
    mesh = organ_mesh(scenario)
    grid = RegionOfInterest(scenario.roi_xy_m).grid(n=30)
    targets = grid[np.random.default_rng(0).choice(len(grid), n_probes, replace=False)]
    robot = subprocess.Popen(
        [sys.executable, "-m", "diagrams.cli", "robot-sim", scenario_name, "--level", "servo"]
        + ["--clock", "lockstep", "--lcm-url", url, "--idle-timeout", "5"],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        station = _make_servo(scenario, mesh, targets, None, DrakeLcm(url))
        servo, _, _ = RunPalpation(station, n_probes)
        servo_wall = station.extra["advance_s"]
        stats = station.extra["link"].stats()
    finally:
        _, err = robot.communicate(timeout=120)
    dynamic_station = MakeProbingStation(scenario, targets, "dynamic", organ_C=mesh)
    dynamic, _, simulator = RunPalpation(dynamic_station, n_probes)
    dynamic_wall = dynamic_station.extra["advance_s"]
    contact, slope = [], []
    for a, b in zip(servo, dynamic, strict=True):
        if a.n_samples and b.n_samples:
            contact.append(np.linalg.norm(a.contact_point - b.contact_point))
            ka, kb = (
                fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal).slope_N_per_m
                for r in (a, b)
            )
            slope.append(abs(ka / kb - 1.0))
    return {
        "probes": n_probes,
        "statuses_equal": [a.status for a in servo] == [b.status for b in dynamic],
        "servo_wall_per_probe_s": servo_wall / n_probes,
        "dynamic_wall_per_probe_s": dynamic_wall / n_probes,
        "dynamic_simulated_per_probe_s": simulator.get_context().get_time() / n_probes,
        "contact_point_max_difference_um": 1e6 * max(contact) if contact else None,
        "slope_max_relative_difference": max(slope) if slope else None,
        "link": stats,
        "robot_log": err.strip().splitlines()[-1] if err.strip() else "",
    }


def stable_gain(delay_steps):
    """The largest g for which z^(d+1) - z^d + g = 0 has every root inside
    the unit circle (the admittance loop with a round trip of d periods)."""
    lo, hi = 0.0, 2.0
    for _ in range(60):
        g = 0.5 * (lo + hi)
        # z^(d+1) - z^d + g (for d = 0 the last two terms share z^0).
        coefficients = np.zeros(delay_steps + 2)
        coefficients[0] = 1.0
        coefficients[1] -= 1.0
        coefficients[-1] += g
        if np.max(np.abs(np.roots(coefficients))) < 1.0:
            lo = g
        else:
            hi = g
    return lo


def print_stats(title, stats):
    print(f"\n{title}")
    for key, value in stats.items():
        if isinstance(value, dict):
            text = ", ".join(
                f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in value.items()
            )
            print(f"  {key}: {text}")
        else:
            print(f"  {key}: {value:.3f}" if isinstance(value, float) else f"  {key}: {value}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall-clock run, s")
    parser.add_argument("--probes", type=int, default=3, help="probe cycles to compare")
    parser.add_argument("--scenario", default="multimodal")
    parser.add_argument("--out", help="also write what it prints to this file")
    parser.add_argument("--spring-robot", metavar="URL", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.spring_robot:
        spring_robot(args.spring_robot)
        return 0
    if args.out:
        import contextlib
        import io

        text = io.StringIO()
        with contextlib.redirect_stdout(_Tee(sys.stdout, text)):
            status = _bench(args)
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            f.write(
                f"$ python -m analysis.bench_servo --seconds {args.seconds:g} --probes "
                f"{args.probes} --scenario {args.scenario}\n{text.getvalue()}"
            )
        return status
    return _bench(args)


class _Tee:
    def __init__(self, *streams):
        self._streams = streams

    def write(self, data):
        for stream in self._streams:
            stream.write(data)

    def flush(self):
        for stream in self._streams:
            stream.flush()


def _bench(args):
    port = 20000 + os.getpid() % 20000
    wire = bench_wire(args.seconds, f"udpm://239.241.129.95:{port}?ttl=0")
    print_stats(
        f"1. The wire at the wall clock: {args.seconds:g} s at {1 / PERIOD_S:.0f} Hz against "
        "a kinematic robot in another process (udpm, ttl=0)",
        wire,
    )
    plant = bench_plant_realtime(args.scenario, 2.0)
    print(
        f"\n2. Drake's plant as a servo robot ({args.scenario}, h = {PERIOD_S * 1e3:g} ms, "
        "stepping as fast as it goes)"
    )
    for name, m in plant.items():
        print(
            f"  {name}: {m['simulated_s']:.1f} s simulated in {m['wall_s']:.2f} s wall, "
            f"realtime factor {m['realtime_factor']:.2f}"
        )
    cycle = bench_probe_cycle(args.scenario, args.probes, f"udpm://239.241.129.96:{port}?ttl=0")
    print(
        f"\n3. The probe cycle ({args.scenario}, {args.probes} probes): servo level, the "
        "simulated robot in another process (lockstep), against the in-process dynamic "
        "station"
    )
    print(
        f"  wall per probe: servo {cycle['servo_wall_per_probe_s']:.2f} s, dynamic "
        f"{cycle['dynamic_wall_per_probe_s']:.2f} s (ratio "
        f"{cycle['servo_wall_per_probe_s'] / cycle['dynamic_wall_per_probe_s']:.2f}); "
        f"simulated per probe {cycle['dynamic_simulated_per_probe_s']:.2f} s"
    )
    print(
        f"  records: statuses equal {cycle['statuses_equal']}, contact points within "
        f"{cycle['contact_point_max_difference_um']:.2f} um, slopes within "
        f"{100 * cycle['slope_max_relative_difference']:.2f} %"
    )
    print_stats("  the link in lockstep", cycle["link"])
    print(f"  {cycle['robot_log']}")
    print(
        f"\n4. What latency the servo level needs (admittance Kf = {FORCE_GAIN} m/(s N), "
        f"h = {PERIOD_S * 1e3:g} ms): the stiffest tissue the force loop holds"
    )
    print("  round trip (periods, ms) | largest Kf k h | stiffest k (N/m)")
    for d in (0, 1, 2, 3, 5, 10, 25):
        g = stable_gain(d)
        print(
            f"  {d:3d} {d * PERIOD_S * 1e3:6.0f} ms | {g:.3f} | {g / (FORCE_GAIN * PERIOD_S):.0f}"
        )
    latency = wire["latency_ms"]
    if latency is not None:
        d99 = int(np.ceil(latency["p99"] / (PERIOD_S * 1e3)))
        g = stable_gain(d99)
        print(
            f"  this machine's 99th-percentile round trip ({latency['p99']:.2f} ms, {d99} "
            f"periods): tissue up to {g / (FORCE_GAIN * PERIOD_S):.0f} N/m"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
