"""The sample rate this machine keeps: the paced loop (pacing: realtime) at 1, 2, 5 and
10 kHz against lock-step at the same rate (issue 10).

For each rate, the three nodes run the benchmark scenario for ``--duration`` seconds
of (wall = simulated) time with the stage paced by the wall clock, and the figures come
from the log: deadline misses, the effective delay (how many samples old the applied
command was), how late samples were released, and the RMS error against the lock-step
run of the same scenario (from ``simulate``, which is the lock-step ROS run to the bit).

    .venv/bin/python benchmarks/bench_paced.py [--duration 2] [--rates 1000,2000,5000,10000]
                                               [--cpus auto|none|S/C/L] [--command-spin-us US]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--rates", default="1000,2000,5000,10000")
    parser.add_argument("--cpus", default="auto", metavar="auto|none|S/C/L")
    parser.add_argument(
        "--command-spin-us",
        type=float,
        default=None,
        help="the stage's command_spin_us (default: what --cpus gives it)",
    )
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from precision_stage_ros.analysis.report import analyze
    from precision_stage_ros.app.pipeline import describe_placement, run_pipeline
    from precision_stage_ros.app.ros_env import DomainLease, placement
    from precision_stage_ros.evaluate.simulation import simulate
    from precision_stage_ros.params.config import default_params_file, load_scenario
    from precision_stage_ros.params.modes import ControlMode

    chosen = placement(args.cpus, paced=True)
    spin = (
        "" if args.command_spin_us is None else f"; stage command_spin_us {args.command_spin_us:g}"
    )
    print(
        f"machine: {os.cpu_count()} CPUs; {args.duration:g} s per run, adaptive, "
        f"--cpus {args.cpus}: {describe_placement(chosen)}{spin}"
    )
    print(
        "| rate | samples | deadline misses | on time | 1 late | 2 late | 3+ late | none "
        "| released late p99 | RMS error paced | RMS error lock-step |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp, DomainLease() as lease:
        for rate in (float(r) for r in args.rates.split(",")):
            shared = {"sample_rate_hz": rate}
            overrides = {**chosen}
            stage = {**overrides.get("stage", {}), **shared, "duration_s": args.duration}
            stage["pacing"] = "realtime"
            if args.command_spin_us is not None:
                stage["command_spin_us"] = args.command_spin_us
            controller = {**overrides.get("controller", {}), **shared}
            log = Path(tmp) / f"paced-{rate:g}.mcap"
            run_pipeline(
                params_file=default_params_file(),
                mode=ControlMode.ADAPTIVE,
                mcap_path=log,
                domain_id=lease.domain_id,
                overrides={**overrides, "stage": stage, "controller": controller},
            )
            result = analyze(log)
            assert result.timing is not None and result.timing.delay is not None
            d = result.timing.delay
            share = {k: 100.0 * v / d.samples for k, v in d.by_delay.items()}
            scenario = load_scenario(
                overrides={"stage": {**shared, "duration_s": args.duration}, "controller": shared}
            ).with_mode(ControlMode.ADAPTIVE)
            lockstep = simulate(scenario.stage, scenario.controller).metrics()
            print(
                f"| {rate / 1000:g} kHz | {d.samples} | {d.deadline_misses} | {share[0]:.1f} % "
                f"| {share[1]:.1f} % | {share[2]:.1f} % | {share[3]:.1f} % "
                f"| {100.0 * d.none / d.samples:.1f} % | {d.release_late.p99_us:.0f} us "
                f"| {result.rms_error_um:.3f} um | {lockstep.rms_error_um:.3f} um |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
