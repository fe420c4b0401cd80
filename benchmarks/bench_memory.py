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
3. ``--report PATIENT``: one whole ``eits report PATIENT`` (processing, comparison, the
   bench worker, every page's kernel) from an empty cache, in a copy of the study folder
   (its raw files linked, not copied), while this process walks the report's process
   tree from its root every 0.15 s and sums each process's proportional set size (PSS,
   ``/proc/PID/smaps_rollup``: a page shared by n processes counts 1/n in each, so the
   sum is what the tree holds) and its RSS; the peak, and what made it up, printed.

Prints Markdown and writes it between the ``memory`` markers of benchmarks/RESULTS.md.

    .venv/bin/python benchmarks/bench_memory.py [--registry R --patient P | --hours H]
        [--no-capacity] [--no-write]
    .venv/bin/python benchmarks/bench_memory.py --report demo [--registry R] [--set K=V]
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
#: The section of ``--report`` (after the one above).
REPORT_MARKERS = ("<!-- memory-report: benchmarks/bench_memory.py --report -->",
                  "<!-- /memory-report -->")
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


#: How often :func:`tree_peak` samples the process tree (s).
TREE_PERIOD_S = 0.15


def _children() -> dict[int, list[int]]:
    """Every process's children, from the parent id in each ``/proc/PID/stat``."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rpartition(")")[2].split()[1])
            except (OSError, ValueError, IndexError):  # ended meanwhile
                continue
            kids.setdefault(ppid, []).append(int(d))
    return kids


def _tree(root: int) -> list[int]:
    """``root`` and every process below it."""
    kids, out, todo = _children(), [], [root]
    while todo:
        out.append(pid := todo.pop())
        todo += kids.get(pid, [])
    return out


def _rollup(pid: int) -> dict | None:
    """A process's ``Pss``, ``Pss_Anon``, ``Pss_File`` and ``Rss`` in MB (``smaps_rollup``),
    or None once it has ended."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            lines = f.read().splitlines()[1:]
    except OSError:
        return None
    d = {}
    for line in lines:
        k, _, v = line.partition(":")
        if k in ("Rss", "Pss", "Pss_Anon", "Pss_File"):
            d[k] = int(v.split()[0]) / 1024
    return d if "Pss" in d else None


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline") as f:
            return f.read().replace("\0", " ").strip()
    except OSError:
        return ""


def _role(pid: int, root: int, root_cmd: str) -> str:
    """What a process of the report's tree is: the report itself, a page's kernel (named
    by its ``--EitsPage.name``, :func:`eits.reporting.runner.run_notebook`), a forked
    worker of the report (same command line; numbered in order of start by
    :func:`tree_peak`), or its program."""
    cmd = _cmdline(pid)
    if pid == root:
        return "eits report"
    if "ipykernel_launcher" in cmd:
        page = [a.partition("=")[2] for a in cmd.split() if a.startswith("--EitsPage.name=")]
        return f"kernel {page[0] if page else pid}"
    if cmd == root_cmd:
        return "worker"
    return Path(cmd.split()[0]).name if cmd else f"pid {pid}"


def tree_peak(cmd: list[str], env: dict, period_s: float = TREE_PERIOD_S) -> dict:
    """Run ``cmd`` and sample its process tree every ``period_s`` until it ends: the peak of
    the summed PSS (the processes and their shares at that moment), the peak of the summed
    RSS, each role's own peak PSS and the times it was first and last seen (``span_s``),
    and a timeline (``t_s``, summed PSS, PSS by role)."""
    log = tempfile.TemporaryFile("w+")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    root_cmd = _cmdline(proc.pid)
    roles: dict[int, str] = {}
    n_workers = 0
    peak = {"pss_mb": 0.0}
    rss_peak, role_peak, span, timeline = 0.0, {}, {}, []
    while proc.poll() is None:
        t = time.perf_counter() - t0
        if not root_cmd.endswith(" ".join(cmd[1:])):  # (not yet exec'd)
            root_cmd = _cmdline(proc.pid)
        now = {}
        for pid in _tree(proc.pid):
            r = _rollup(pid)
            if r is not None:
                if pid not in roles:
                    roles[pid] = _role(pid, proc.pid, root_cmd)
                    if roles[pid] == "worker":
                        n_workers += 1
                        roles[pid] = f"worker {n_workers}"
                now[pid] = r
        pss = sum(r["Pss"] for r in now.values())
        by_role: dict[str, float] = {}
        for pid, r in now.items():
            by_role[roles[pid]] = by_role.get(roles[pid], 0.0) + r["Pss"]
        for k, v in by_role.items():
            role_peak[k] = max(role_peak.get(k, 0.0), v)
            span.setdefault(k, [t, t])[1] = t
        rss_peak = max(rss_peak, sum(r["Rss"] for r in now.values()))
        timeline.append((t, pss, by_role))
        if pss > peak["pss_mb"]:
            peak = {"pss_mb": pss, "t_s": t, "rss_mb": sum(r["Rss"] for r in now.values()),
                    "processes": sorted(((roles[p], p, r) for p, r in now.items()),
                                        key=lambda x: -x[2]["Pss"])}
        time.sleep(period_s)
    log.seek(0)
    out = log.read()
    if proc.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{out[-3000:]}")
    return {"peak": peak, "rss_peak_mb": rss_peak, "role_peak_mb": role_peak, "span_s": span,
            "timeline": timeline, "wall_s": time.perf_counter() - t0, "output": out,
            "samples": len(timeline)}


def study_copy(registry: Path, into: Path) -> Path:
    """A study folder at ``into`` with ``registry``'s raw files linked (never written) and
    its sensors and registry copied, no cache and no reports: its registry path."""
    import shutil

    src = registry.resolve().parent
    (into / "raw").mkdir(parents=True)
    for f in sorted((src / "raw").rglob("*")):  # (raw/days/, raw/study/ too)
        if f.is_file() and not f.name.startswith("."):
            link = into / "raw" / f.relative_to(src / "raw")
            link.parent.mkdir(parents=True, exist_ok=True)
            os.symlink(f.resolve(), link)
    shutil.copytree(src / "sensors", into / "sensors")
    shutil.copy(registry, into / registry.name)
    return into / registry.name


def report_tree(registry: Path, patient: str, sets: list[str], workdir: Path,
                every_s: float = 20.0) -> str:
    """Markdown of one ``eits report`` from an empty cache (module docstring, 3.)."""
    reg = study_copy(registry, workdir / "data")
    env = {**os.environ, "EITS_REGISTRY": str(reg)}
    eits = str(Path(sys.executable).with_name("eits"))
    cmd = [eits, "report", patient] + [a for s in sets for a in ("--set", s)]
    res = tree_peak(cmd, env)
    p = res["peak"]
    rows = [f"`eits report {patient}` from an empty cache: {res['wall_s']:.0f} s, "
            f"{res['samples']} samples of the process tree every {TREE_PERIOD_S} s. Peak "
            f"**{p['pss_mb']:.0f} MB PSS** (summed RSS then {p['rss_mb']:.0f} MB; the "
            f"summed RSS's own peak {res['rss_peak_mb']:.0f} MB) at {p['t_s']:.0f} s, made "
            "of:", "", "| process | pid | PSS (MB) | of it anonymous | file | RSS (MB) | "
            "its own peak PSS (MB) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for role, pid, r in p["processes"]:
        rows.append(f"| {role} | {pid} | {r['Pss']:.0f} | {r['Pss_Anon']:.0f} | "
                    f"{r['Pss_File']:.0f} | {r['Rss']:.0f} | {res['role_peak_mb'][role]:.0f} |")
    pages = [(t, pss, by) for t, pss, by in res["timeline"]
             if any(k.startswith("kernel") for k in by)]
    if pages:  # the pages' phase: what stays when the processing is bounded
        t, pss, by = max(pages, key=lambda x: x[1])
        rows += ["", f"While the pages run, the peak is {pss:.0f} MB PSS at {t:.0f} s: "
                 + ", ".join(f"{k} {v:.0f}" for k, v in sorted(by.items(),
                                                                key=lambda x: -x[1])) + "."]
    names = sorted(res["role_peak_mb"], key=lambda k: res["span_s"][k][0])
    rows += ["", "Each process, in order of start:", "",
             "| process | from s | to s | its own peak PSS (MB) |", "|---|---:|---:|---:|"]
    rows += [f"| {k} | {res['span_s'][k][0]:.0f} | {res['span_s'][k][1]:.0f} | "
             f"{res['role_peak_mb'][k]:.0f} |" for k in names]
    rows += ["", "Timeline (PSS in MB, the sample nearest each time):", "",
             "| s | total | " + " | ".join(names) + " |",
             "|---:|---:|" + "---:|" * len(names)]
    last = -every_s
    for t, pss, by in res["timeline"]:
        if t - last >= every_s:
            last = t
            rows.append(f"| {t:.0f} | {pss:.0f} | " + " | ".join(
                f"{by[k]:.0f}" if k in by else "" for k in names) + " |")
    tail = [line for line in res["output"].splitlines() if line.strip()][-1:]
    said = tail[0].replace(str(workdir), "COPY") if tail else ""
    rows += ["", f"The report said: `{said}`"]
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--registry", default=os.environ.get(
        "EITS_REGISTRY", str(ROOT / "data" / "patients.toml")))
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
    ap.add_argument("--report", metavar="PATIENT", default=None,
                    help="instead: the whole process tree of `eits report PATIENT` from an "
                         "empty cache, in a copy of the registry's study folder")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a setting for --report (as `eits report --set`)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="the study folder copy of --report (default: a temporary one, "
                         "deleted); must not exist")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from eits.config import load_registry
    from eits.reporting import git_commit

    if args.report:
        with tempfile.TemporaryDirectory() as tmp:
            work = args.workdir or Path(tmp) / "study"
            text = "\n".join([
                f"### The process tree of `eits report {args.report}`", "",
                f"Commit {git_commit()}, {time.strftime('%Y-%m-%d')}"
                + (f", settings {' '.join(args.set)}" if args.set else "") + ".", "",
                report_tree(Path(args.registry), args.report, args.set, work)])
        print(text)
        if not args.no_write:
            import bench_clinical

            bench_clinical.write_results(RESULTS, text, REPORT_MARKERS)
        return 0

    with tempfile.TemporaryDirectory() as tmp:
        registry, patient = args.registry, args.patient
        if args.hours:
            import bench

            registry, patient = bench.make_project(Path(tmp), [0], args.hours, 1), "p0"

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
