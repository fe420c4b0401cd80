"""Peak memory of one patient's processing step by step, and of the chunked pieces on a
recording of the AX6's capacity (issue 24, bounded memory).

1. :func:`eits.pipeline.process` (no cache) in a fresh child process while a thread
   samples the child's own resident set every 20 ms (``/proc/self/status``: ``VmRSS``,
   its anonymous part ``RssAnon`` and mapped file pages ``RssFile``); each sample is put
   in the step that was running (the steps' timings, in order).
2. The chunked reader (:class:`eits.io.cwa_chunks.CwaChunks`: the plan, then every chunk)
   and the chunked offline estimator (:func:`eits.orientation.offline.offline_chunked`,
   the orientation in a ``.npy`` file on disk) on a recording of 79.4 M samples (the
   AX6's capacity: 4.6 days at 200 Hz), made by tiling the demo's blocks one copy after
   the other (sequence ids continued, timestamps shifted by whole seconds, checksums
   rewritten): the content repeats, the size and the work are a real file's.

Prints Markdown and writes it between the ``memory`` markers of benchmarks/RESULTS.md.

    .venv/bin/python benchmarks/bench_memory.py [--registry R --patient P | --hours H]
        [--no-capacity] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "out"
RESULTS = ROOT / "benchmarks" / "RESULTS.md"
MARKERS = ("<!-- memory: benchmarks/bench_memory.py -->", "<!-- /memory -->")
#: The AX6's capacity in samples (issue 24: 4.6 days at 200 Hz).
CAPACITY_SAMPLES = 79_400_000

STATUS = r"""
import json, resource, sys, threading, time, warnings
warnings.simplefilter("ignore")

def status():
    d = {}
    for line in open("/proc/self/status"):
        k, _, v = line.partition(":")
        if k in ("VmRSS", "RssAnon", "RssFile", "VmHWM"):
            d[k] = int(v.split()[0]) / 1024
    return d

samples, stop = [], threading.Event()
def sample():
    while not stop.is_set():
        samples.append((time.perf_counter(), status()))
        time.sleep(0.02)
threading.Thread(target=sample, daemon=True).start()
"""

PROCESS = STATUS + r"""
from eits.config import load_registry
from eits.params import PipelineParams
from eits.pipeline import process
reg = load_registry(sys.argv[1])
params = PipelineParams.from_dict(json.loads(sys.argv[3]))
t0 = time.perf_counter()
r = process(sys.argv[2], registry=reg, params=params, cache=False, progress=False)
t_end = time.perf_counter()
stop.set()
print(json.dumps({"t0": t0, "t_end": t_end, "timings": r.timings_s, "samples": samples,
                  "n": r.qc["n_samples"], "fs_hz": r.qc["fs_hz"], "hwm_mb": status()["VmHWM"],
                  "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

CHUNKED = STATUS + r"""
import numpy as np
from eits.io.cwa_chunks import CwaChunks
from eits.ondisk import NpyFile
from eits.orientation.offline import offline_chunked
marks = {}
t0 = time.perf_counter()
cw = CwaChunks(sys.argv[1])
marks["plan"] = (time.perf_counter() - t0, status()["VmHWM"])
t0 = time.perf_counter()
n = sum(c.n_samples for c in cw.chunks(int(sys.argv[3])))
marks["every chunk decoded"] = (time.perf_counter() - t0, status()["VmHWM"])

def read(k0, k1):
    r = cw.select(k0, k1)
    return r.acc_g, r.gyr_dps, r.t_s

q = NpyFile.create(sys.argv[2], (cw.n_samples, 4), np.float32)
t0 = time.perf_counter()
offline_chunked(read, cw.n_samples, q, cw.recording.segments, chunk_samples=int(sys.argv[3]))
marks["offline estimator (reads each chunk twice)"] = (time.perf_counter() - t0,
                                                        status()["VmHWM"])
stop.set()
print(json.dumps({"n": n, "marks": marks, "hwm_mb": status()["VmHWM"],
                  "n_blocks": int(cw.recording.qc["n_blocks_read"])}))
"""

STEPS = ["read", "calibrate", "align", "periods", "chain", "epochs"]


def _child(code: str, *args) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                         text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def process_table(res: dict) -> str:
    """Each step's peak from the samples taken while it ran (steps in order from the
    start of :func:`process`; without the cache the file is hashed beside the read)."""
    tm = res["timings"]
    edges, t = [], res["t0"]
    for s in STEPS:
        edges.append((s, t, t + tm[s]))
        t += tm[s]
    edges.append(("save", t, res["t_end"]))
    rows = ["| step | s | peak RSS (MB) | of it anonymous (MB) | file pages (MB) |",
            "|---|---:|---:|---:|---:|"]
    for name, a, b in edges:
        sel = [d for ts, d in res["samples"] if a <= ts < b]
        if sel:
            top = max(sel, key=lambda d: d["VmRSS"])
            rows.append(f"| {name} | {b - a:.2f} | {top['VmRSS']:.0f} | {top['RssAnon']:.0f} "
                        f"| {top['RssFile']:.0f} |")
    hours = res["n"] / res["fs_hz"] / 3600
    rows.append(f"\n{res['n']:,} samples ({hours:.1f} h at {res['fs_hz']:.0f} Hz): peak "
                f"(VmHWM) {res['hwm_mb']:.0f} MB, process {res['t_end'] - res['t0']:.1f} s")
    return "\n".join(rows)


def tiled_cwa(src: Path, out: Path, n_samples: int) -> int:
    """Write ``out``: copies of ``src``'s blocks one after the other until ``n_samples``
    (see the module docstring); returns the samples written."""
    from eits.io.cwa import block_checksum, unpack_timestamps
    from eits.io.cwa_write import pack_timestamps

    data = np.fromfile(src, np.uint8)
    blocks = data[1024:].reshape(-1, 512)
    sec, _ = unpack_timestamps(blocks[:, 14:18].copy().view("<u4").reshape(-1))
    span = int(np.ceil(sec.max() - sec.min())) + 2
    count = np.cumsum(blocks[:, 28:30].copy().view("<u2").reshape(-1).astype(np.int64))
    written = 0
    with open(out, "wb") as f:
        f.write(data[:1024].tobytes())
        for k in range(-(-n_samples // int(count[-1]))):
            keep = min(len(blocks), int(np.searchsorted(count, n_samples - written)) + 1)
            b = blocks[:keep].copy()
            b[:, 10:14].view("<u4").reshape(-1)[:] += np.uint32(k * len(blocks))
            b[:, 14:18].view("<u4").reshape(-1)[:] = pack_timestamps(sec[:keep] + k * span)
            b[:, 510:512] = block_checksum(b).view(np.uint8).reshape(-1, 2)
            f.write(b.tobytes())
            written += int(count[keep - 1])
    return written


def capacity_table(src: Path, chunk_samples: int, n_samples: int = CAPACITY_SAMPLES) -> str:
    OUT.mkdir(parents=True, exist_ok=True)
    cwa, q = OUT / "capacity.cwa", OUT / "capacity_q.npy"
    try:
        n = tiled_cwa(src, cwa, n_samples)
        res = _child(CHUNKED, cwa, q, chunk_samples)
    finally:
        for f in (cwa, q):
            if f.exists():
                os.remove(f)
    rows = [f"{n:,} samples ({res['n_blocks']:,} blocks, tiled from {src.name}), chunks of "
            f"{chunk_samples:,} samples:\n",
            "| stage | s | peak RSS so far (MB) |", "|---|---:|---:|"]
    rows += [f"| {k} | {s:.1f} | {m:.0f} |" for k, (s, m) in res["marks"].items()]
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--registry", default=str(ROOT / "data" / "patients.toml"))
    ap.add_argument("--patient", default="demo")
    ap.add_argument("--hours", type=float, default=None,
                    help="a simulated patient of this length instead (a temporary project)")
    ap.add_argument("--chunk-samples", type=int, default=1 << 20)
    ap.add_argument("--chunk-h", type=float, default=1.0,
                    help="process once more with chunk.chunk_h = this (0: not)")
    ap.add_argument("--capacity-samples", type=int, default=CAPACITY_SAMPLES,
                    help="samples of the tiled file (default: the AX6's capacity, 1 GB on "
                         "disk while it runs)")
    ap.add_argument("--no-capacity", action="store_true", help="skip the tiled file")
    ap.add_argument("--no-write", action="store_true", help="print only, leave RESULTS.md")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from eits.config import load_registry

    with tempfile.TemporaryDirectory() as tmp:
        registry, patient = args.registry, args.patient
        if args.hours:
            import bench

            registry, patient = bench.make_project(Path(tmp), [0], args.hours, 1), "p0"
        from eits.reporting import git_commit

        md = ["## Memory (`benchmarks/bench_memory.py`, issue 24)", "",
              f"Commit {git_commit()}, {time.strftime('%Y-%m-%d')}; wall-clock times on a "
              "2-core machine shared with other jobs.", "",
              f"### `process` of patient {patient}, step by step", "",
              process_table(_child(PROCESS, registry, patient, "{}"))]
        if args.chunk_h:
            md += ["", f"With `chunk.chunk_h = {args.chunk_h:g}` (the orientation and the "
                   "epochs in chunks, the orientation on disk):", "",
                   process_table(_child(PROCESS, registry, patient,
                                        json.dumps({"chunk.chunk_h": args.chunk_h})))]
        if not args.no_capacity:
            src = load_registry(registry).patient(patient).recording
            md += ["", "### The chunked pieces on the AX6's capacity", "",
                   capacity_table(Path(src), args.chunk_samples, args.capacity_samples)]
    text = "\n".join(md)
    print(text)
    if not args.no_write:
        import bench_clinical

        bench_clinical.write_results(RESULTS, text, MARKERS)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
