"""Wall time of a 100-probe ``palpate replay``, start-up included, beside the real robot.

Runs the command line in a fresh Python process (interpreter start, imports,
reading the MAT file, the ground truth, 19 + 100 probes, the log, the JSON
and the three figures) several times, and prints the median beside the
target (5 s) and beside the time the real robot took for the same probes
(the file's recorded ``CompletionTime`` per probe).

    python -m analysis.bench_replay [--repeats 5] [--dataset whole_region_model_v2]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from models.data import robot_data_path
from systems.estimation.probing_data import load_probing_data

TARGET_S = 5.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--dataset", default="whole_region_model_v2")
    parser.add_argument("--strategy", default="ei")
    args = parser.parse_args(argv)
    path = robot_data_path(args.dataset)
    if not os.path.exists(path):
        parser.error(f"{path} is absent; set PALPATION_DATA")
    times = []
    with tempfile.TemporaryDirectory() as out:
        for seed in range(args.repeats):
            cmd = [
                sys.executable,
                "-m",
                "diagrams.cli",
                "replay",
                path,
                "--strategy",
                args.strategy,
                "--probes",
                "100",
                "--seed",
                str(seed),
                "--out",
                out,
            ]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    median = float(np.median(times))
    robot = load_probing_data(path).completion_time_s
    print(
        f"palpate replay {args.dataset} --strategy {args.strategy} --probes 100 "
        f"(119 probes, figures included), {args.repeats} runs:"
    )
    print(
        f"  wall time median {median:.2f} s (min {min(times):.2f}, max {max(times):.2f}); "
        f"target <= {TARGET_S:.0f} s: {'met' if median <= TARGET_S else 'MISSED'} "
        f"({median / TARGET_S:.2f} of it)"
    )
    if robot:
        real = 119 * float(np.median(list(robot.values())))
        print(
            f"  the real robot: {np.median(list(robot.values())):.1f} s per probe "
            f"(median of {len(robot)} recorded), {real:.0f} s for 119 probes: the replay "
            f"is {real / median:.0f}x faster"
        )


if __name__ == "__main__":
    main()
