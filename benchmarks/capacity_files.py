"""The test files of issue 24 (bounded memory), each as a study folder a report runs on.

- ``capacity``: the AX6's capacity, a simulated 79.4 M-sample recording (4.6 days at
  200 Hz: here 4.66 days of wear, :data:`FILES`);
- ``9d``: 9 days at 100 Hz (78 M samples).

Each is the multi-day demo patient (:func:`eits.simulate.study.make_days_demo`: meals,
toilet visits, side turns, adherence declining, re-taped on day 3) on the demo sensor,
with a regimen of 5 days of SUPER-DMEK positioning, in ``OUT/<name>/``: ``data/raw/days/
demo_<days>d.cwa`` and its truth, the demo cube, ``data/sensors/5963777.toml`` (calibrated
from the cube) and ``data/patients.toml``. Then::

    EITS_REGISTRY=OUT/capacity/data/patients.toml eits report demo-4.66d

Each file is simulated in a child process whose peak resident memory (``VmHWM`` after
the simulation, then ``ru_maxrss`` with the sensor's calibration) and time are printed
with the file's samples and size. The recording is written a chunk
at a time (:func:`eits.simulate.patient.write_patient`); ``--whole`` simulates it held
whole instead (``simulate_patient`` then ``write_simulation``, the path before; no
registry), to compare.

    .venv/bin/python benchmarks/capacity_files.py --out /tmp/eits-capacity [--only 9d]
        [--whole] [--days D --fs HZ]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

#: name -> (days, Hz): the files of issue 24. The demo sensor's clock runs 2.48 % slow
#: (its ``SensorErrors.fs_rel_error``), so 4.6 days of wear (and the 1.3 h before surgery
#: and after removal) hold 78.4 M samples at 200 Hz; 4.66 days hold the 79.4 M.
FILES = {"capacity": (4.66, 200.0), "9d": (9.0, 100.0)}
#: Days of the regimen in their registry entries (SUPER-DMEK, 5 days supine).
SUPINE_DAYS = 5.0

MAKE = r"""
import json, sys, warnings
warnings.simplefilter("ignore")
from pathlib import Path

def hwm_mb():
    return next(int(x.split()[1]) for x in open("/proc/self/status")
                if x.startswith("VmHWM")) / 1024

out, days, fs, whole = Path(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
if whole == "1":
    from eits.simulate import simulate_patient, write_simulation
    from eits.simulate.demo import DEMO_DEVICE_ID, DEMO_SEED, multi_day_params
    from eits.simulate.errors import SensorErrors
    import numpy as np
    p = multi_day_params(days, retape_day=3 if days >= 3 else None, fs_hz=fs)
    sim = simulate_patient(p, SensorErrors.random(np.random.default_rng(DEMO_SEED)),
                           seed=DEMO_SEED + 5, device_id=DEMO_DEVICE_ID)
    out.mkdir(parents=True, exist_ok=True)
    cwa, _ = write_simulation(sim, out / f"demo_{days:g}d.cwa")
    n = sim.recording.n_samples
    hwm = hwm_mb()
else:
    from eits.calibration import estimate_from_cube
    from eits.config import load_registry
    from eits.io import read_cwa
    from eits.simulate.study import make_days_demo
    reg = make_days_demo(out / "data" / "raw", days, fs_hz=fs, supine_days=float(sys.argv[5]),
                         registry=out / "data" / "patients.toml")
    hwm = hwm_mb()  # (the simulation's own peak; the calibration's below)
    r = load_registry(reg)
    (pid,) = r.patients
    for sensor in r.sensors.values():
        estimate_from_cube(read_cwa(sensor.cube_recording)).calibration.save(r.sensors_dir)
    cwa = r.patient(pid).recording
    n = None
print(json.dumps({"cwa": str(cwa), "n": n, "sim_peak_mb": hwm}))
"""


def make(out: Path, days: float, fs_hz: float, whole: bool) -> dict:
    """One file in a child process: its path, samples, size, time and peak RSS."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", MAKE, str(out), str(days), str(fs_hz),
                             "1" if whole else "0", str(SUPINE_DAYS)],
                            stdout=subprocess.PIPE, text=True)
    stdout = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    if status:
        raise RuntimeError(f"simulating {days:g} days at {fs_hz:g} Hz failed ({status})")
    res = json.loads(stdout.strip().splitlines()[-1])
    cwa = Path(res["cwa"])
    n = res["n"] if res["n"] is not None else _samples(cwa)
    return {"cwa": cwa, "n": n, "mb": cwa.stat().st_size / 1e6, "s": time.perf_counter() - t0,
            "peak_mb": usage.ru_maxrss / 1024, "sim_peak_mb": res["sim_peak_mb"]}


def _samples(cwa: Path) -> int:
    """Samples of a .cwa file from its blocks' counts (a few bytes a block read)."""
    import numpy as np

    blocks = np.memmap(cwa, np.uint8, mode="r", offset=1024).reshape(-1, 512)
    return int(sum(blocks[k:k + 65536, 28:30].copy().view("<u2").astype(np.int64).sum()
                   for k in range(0, len(blocks), 65536)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True,
                    help="folder of the study folders (OUT/capacity, OUT/9d)")
    ap.add_argument("--only", choices=sorted(FILES), default=None)
    ap.add_argument("--days", type=float, default=None, help="instead: one file of D days")
    ap.add_argument("--fs", type=float, default=100.0, help="its rate, Hz (with --days)")
    ap.add_argument("--whole", action="store_true",
                    help="simulate each held whole (the path before), to compare")
    args = ap.parse_args(argv)
    todo = ({f"{args.days:g}d-{args.fs:g}hz": (args.days, args.fs)} if args.days else
            {k: v for k, v in FILES.items() if args.only in (None, k)})
    rows = ["| file | days | Hz | samples | MB on disk | s | peak RSS of the simulation "
            "(MB) | with the calibration (MB) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, (days, fs) in todo.items():
        r = make(args.out / name, days, fs, args.whole)
        rows.append(f"| {r['cwa']} | {days:g} | {fs:g} | {r['n']:,} | {r['mb']:.0f} | "
                    f"{r['s']:.0f} | {r['sim_peak_mb']:.0f} | {r['peak_mb']:.0f} |")
        print(rows[-1], flush=True)
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
