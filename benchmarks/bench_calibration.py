"""Cube-calibration accuracy over simulated cube recordings (written to .cwa and read back).

Targets (issue 4): gyroscope gain within 0.2 %, gyroscope bias within 0.01 deg/s,
accelerometer offset within 5 mg and gain within 0.5 %, with gyroscope scale errors up
to +-5 %, biases up to +-1 deg/s and hand-made rotations. Two protocols side by side:
the thesis one (360 deg about z, 90 about y and x, each back) with smooth turns, and
360 deg about every axis (thesis discussion) turned in uneven strokes (rate_jitter 0.6).
Usage: python benchmarks/bench_calibration.py [--n 20]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings

import numpy as np

from eits.calibration import estimate_from_cube
from eits.io import read_cwa
from eits.simulate import SensorErrors, simulate_cube, write_simulation

TARGETS = {"gyr gain %": 0.2, "gyr bias dps": 0.01, "acc offset mg": 5.0, "acc gain %": 0.5}
CASES = {"thesis": {"protocol": "thesis", "rate_jitter": 0.0},
         "full_turns, uneven": {"protocol": "full_turns", "rate_jitter": 0.6}}


def run(n: int, protocol: str = "thesis", rate_jitter: float = 0.0) -> dict:
    errs = {k: [] for k in TARGETS}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(n):
            rng = np.random.default_rng(1000 + seed)
            e = SensorErrors.random(rng, gyr_scale=tuple(1 + rng.uniform(-0.05, 0.05, 3)),
                                    gyr_bias_dps=tuple(rng.uniform(-1, 1, 3)))
            sim = simulate_cube(e, seed=seed, angle_error_deg=3.0, protocol=protocol,
                                rate_jitter=rate_jitter)
            path = os.path.join(tmp, f"cube{seed}.cwa")
            write_simulation(sim, path)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cal = estimate_from_cube(read_cwa(path), protocol=protocol).calibration
            bias_true = sim.truth.bias_dps.mean(axis=0)
            errs["gyr gain %"].append(100 * (np.array(cal.gyr_gain) / e.gyr_scale - 1))
            errs["gyr bias dps"].append(np.array(cal.gyr_bias_dps) - bias_true)
            errs["acc offset mg"].append(1000 * (np.array(cal.acc_offset_g) - e.acc_offset_g))
            errs["acc gain %"].append(100 * (np.array(cal.acc_gain) / e.acc_scale - 1))
    return {k: np.abs(np.array(v)) for k, v in errs.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20)
    args = ap.parse_args()
    print(f"cube calibration over {args.n} simulated recordings per protocol "
          "(gyro scale +-5 %, bias +-1 deg/s, hand turns +-3 deg)")
    for name, case in CASES.items():
        t0 = time.perf_counter()
        res = run(args.n, **case)
        print(f"protocol {name} (rate_jitter {case['rate_jitter']}), "
              f"{time.perf_counter() - t0:.1f} s")
        print(f"  {'quantity':<15}{'max |error|':>12}{'rms':>10}{'target':>9}  "
              "per axis max (x, y, z)")
        for k, a in res.items():
            ok = "ok" if a.max() <= TARGETS[k] else "FAIL"
            print(f"  {k:<15}{a.max():12.4f}{np.sqrt((a**2).mean()):10.4f}{TARGETS[k]:9.3f}  "
                  f"{np.array2string(a.max(axis=0), precision=4)}  {ok}")


if __name__ == "__main__":
    main()
