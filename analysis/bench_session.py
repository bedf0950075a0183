"""How long a full quasistatic session takes on each organ of the registration benchmark.

Issue 15's target: a full 119-probe quasistatic session under 60 s on this
machine. This runs the sessions of ``analysis.registration_generalization``
(the organs of ``analysis/scenarios/generalization.yaml``, the pose drawn
per seed, EI, the scenario's budget) one at a time in this process, with
nothing else running, and prints per organ and noise the wall time of the
station's build (the tetrahedra cached from an earlier run) and of the
session (probing, estimation, the final registration), against the target,
and where the session's time went: the prober's contact queries and the
estimator's updates (each timed around its own calls).

    python -m analysis.bench_session [--organs NAME ...] [--noises none paper]
        [--seed 0] [--out analysis/registration/bench_session.md]
"""

import argparse
import os
import platform
import time

from analysis.provenance import emit, short_commit

TARGET_SESSION_S = 60.0


class _Timed:
    """A callable's wall time over its calls: ``wrapped`` is the callable
    timed (a plain function, so it also binds as a method)."""

    def __init__(self, function):
        self.function = function
        self.seconds = 0.0
        self.calls = 0

        def wrapped(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0
                self.calls += 1

        self.wrapped = wrapped


def one_session(name, noise, seed):
    """(build s, session s, contact-query s, queries, estimator s, probes) of one session."""
    from analysis.registration_generalization import _drawn
    from diagrams.station import MakePalpationStation, RunPalpation
    from systems.estimation.loop import PalpationLoop

    scenario, mesh = _drawn(name, noise, seed)
    n = scenario.n_initial + scenario.n_probes
    t0 = time.perf_counter()
    station = MakePalpationStation(
        scenario, fidelity="quasistatic", strategy="ei", seed=seed, organ_C=mesh
    )
    build = time.perf_counter() - t0
    query = _Timed(station.prober._query.force)
    station.prober._query.force = query.wrapped
    observe = _Timed(PalpationLoop.observe)
    PalpationLoop.observe = observe.wrapped
    try:
        t0 = time.perf_counter()
        records, _, _ = RunPalpation(station, n)
        session = time.perf_counter() - t0
    finally:
        PalpationLoop.observe = observe.function
    return build, session, query.seconds, query.calls, observe.seconds, len(records)


def main(argv=None):
    from analysis.registration_generalization import NOISES, SCENARIOS_FILE
    from models.scenarios import scenario_names

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--organs", nargs="+")
    parser.add_argument("--noises", nargs="+", default=list(NOISES), choices=list(NOISES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    names = args.organs or scenario_names(SCENARIOS_FILE)
    # The command as given, so a partial run's table says which it was.
    given = (f" --organs {' '.join(args.organs)}" if args.organs else "") + (
        f" --noises {' '.join(args.noises)}" if args.noises != list(NOISES) else ""
    )
    lines = [
        f"At {short_commit()} on {platform.node()} ({os.cpu_count()} cores), one session at "
        f"a time: `python -m analysis.bench_session{given} --seed {args.seed}`. Target: a full "
        f"session under {TARGET_SESSION_S:.0f} s.",
        "",
        "| organ | noise | probes | build s | session s | within target | contact queries "
        "s (count) | estimator s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    worst = 0.0
    for name in names:
        for noise in args.noises:
            build, session, q_s, q_n, est_s, probes = one_session(name, noise, args.seed)
            worst = max(worst, session)
            lines.append(
                f"| {name} | {noise} | {probes} | {build:.1f} | {session:.1f} | "
                f"{'yes' if session <= TARGET_SESSION_S else 'no'} | {q_s:.1f} ({q_n}) | "
                f"{est_s:.1f} |"
            )
            print(lines[-1], flush=True)
    ratio = worst / TARGET_SESSION_S
    lines += ["", f"Longest session: {worst:.1f} s ({ratio:.2f} of the target)."]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
