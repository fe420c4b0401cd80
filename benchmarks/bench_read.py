"""Reader throughput on a 24 h, 200 Hz AX6 recording (17.28 M samples, ~221 MB), and the
cost of a content hash of the same file (the pipeline's cache key).

Prints MB/s and ns per sample for a cold read (first in the process, numba cache
loaded) and the best of three warm reads, and the memory the samples take. Then the
best of three of: sha256 and blake2b of the file read in chunks (``hashlib.file_digest``),
sha256 of the memory-mapped bytes, and ``read_cwa`` with
``ReadParams(content_hash="sha256")``, which hashes in a second thread while it reads
(hashlib releases the GIL on large buffers and the reader's compiled kernels run without
it, so on two cores the hash can hide behind the read). Last, a damaged copy of the file
(blocks swapped, duplicated, a corrupt timestamp, valid checksums) read warm.
Usage: python benchmarks/bench_read.py [--hours 24] [--file existing.cwa]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
import warnings

import numpy as np
import pandas as pd

from eits.io import CwaWarning, DeviceInfo, ReadParams, Recording, read_cwa, write_cwa


def synthetic(path: str, hours: float) -> None:
    n = int(hours * 3600 * 200)
    rng = np.random.default_rng(1)
    t = 1.7e9 + np.arange(n) / 197.2
    acc = rng.normal(0, 0.05, (n, 3)).astype(np.float32)
    acc[:, 2] += 1
    gyr = rng.normal(0, 2, (n, 3)).astype(np.float32)
    dev = DeviceInfo(1, 1, 0x64, "AX6", 56, 200.0, 8.0, 1000.0)
    nb = -(-n // 40)
    blocks = pd.DataFrame({"sample_start": np.arange(nb) * 40, "sample_count": 40,
                           "temp_c": np.full(nb, 30.0)})
    write_cwa(Recording(t, acc, gyr, blocks, pd.DataFrame(), dev), path)


def best_of(fn, n=3):
    times, out = [], None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def file_hash(path: str, algo: str) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, algo).hexdigest()


def mmap_hash(path: str, algo: str = "sha256") -> str:
    return hashlib.new(algo, memoryview(np.memmap(path, dtype=np.uint8, mode="r"))).hexdigest()


def read_and_hash(path: str):
    """read_cwa hashing the memory-mapped file in a second thread (ReadParams.content_hash)."""
    rec = read_cwa(path, params=ReadParams(content_hash="sha256"))
    return rec, rec.qc["content_hash"]


def damaged_copy(path: str, out: str) -> None:
    """The file with two blocks swapped, one written twice and one timestamp 3 h off,
    every checksum valid: the reader's reordering and time checks at work."""
    from eits.io.cwa import block_checksum, unpack_timestamps
    from eits.io.cwa_write import pack_timestamps

    raw = np.fromfile(path, dtype=np.uint8)
    b = raw[1024:].reshape(-1, 512)
    nb = b.shape[0]
    i, j, k = nb // 4, nb // 2, 3 * nb // 4
    b[[i, i + 1]] = b[[i + 1, i]]
    ts = b[:, 14:18].copy().view("<u4").ravel()
    ts[k] = pack_timestamps(unpack_timestamps(ts[k : k + 1])[0] + 3 * 3600)[0]
    b[:, 14:18] = ts.view(np.uint8).reshape(-1, 4)
    b = np.insert(b, j + 1, b[j], axis=0)
    b[:, 510:512] = block_checksum(b).view(np.uint8).reshape(-1, 2)
    with open(out, "wb") as f:
        f.write(raw[:1024].tobytes())
        b.tofile(f)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--file")
    args = ap.parse_args()
    warnings.simplefilter("ignore", CwaWarning)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.file or os.path.join(tmp, "bench.cwa")
        if not args.file:
            synthetic(path, args.hours)
        size_mb = os.path.getsize(path) / 1e6
        t0 = time.perf_counter()
        rec = read_cwa(path)
        cold = time.perf_counter() - t0
        warm = []
        for _ in range(3):
            del rec
            t0 = time.perf_counter()
            rec = read_cwa(path)
            warm.append(time.perf_counter() - t0)
        best = min(warm)
        n = rec.n_samples
        samples_mb = (rec.acc_g.nbytes + rec.gyr_dps.nbytes) / 1e6
        print(f"read_cwa: {size_mb:.1f} MB, {n:,} samples")
        print(f"  cold  {cold:6.3f} s  {size_mb / cold:7.1f} MB/s  {cold / n * 1e9:6.1f} ns/sample")
        print(f"  warm  {best:6.3f} s  {size_mb / best:7.1f} MB/s  {best / n * 1e9:6.1f} ns/sample"
              f"  (best of {len(warm)})")
        print(f"  samples held as float32: {samples_mb:.0f} MB; times float64: "
              f"{rec.t_s.nbytes / 1e6:.0f} MB")
        del rec

        print(f"content hash of the same file (page cache warm, best of 3), {size_mb:.1f} MB:")
        s_file, h_file = best_of(lambda: file_hash(path, "sha256"))
        s_mmap, h_mmap = best_of(lambda: mmap_hash(path))
        b_file, _ = best_of(lambda: file_hash(path, "blake2b"))
        assert h_file == h_mmap
        for label, sec in (("sha256, file in chunks", s_file), ("sha256, memory map", s_mmap),
                           ("blake2b, file in chunks", b_file)):
            print(f"  {label:26s} {sec:6.3f} s  {size_mb / sec:7.1f} MB/s")
        both, (rec, h_both) = best_of(lambda: read_and_hash(path))
        assert h_both == f"sha256:{h_file}"
        print(f"  read_cwa(content_hash='sha256') {both:6.3f} s wall: {both - best:+.3f} s over "
              f"read_cwa alone (sequential: {best + s_mmap:.3f} s)")
        del rec
        bad = os.path.join(tmp, "damaged.cwa")
        damaged_copy(path, bad)
        sec, rec = best_of(lambda: read_cwa(bad))
        q = rec.qc
        print(f"damaged copy (2 blocks swapped, 1 written twice, 1 timestamp 3 h off): "
              f"{sec:6.3f} s warm; reordered {q['n_blocks_out_of_order']}, duplicates "
              f"{q['n_blocks_duplicate']}, bad time {q['n_blocks_bad_time']} (skipped "
              f"{q['n_blocks_skipped']}), "
              f"{len(rec.segments)} segments, {rec.n_samples:,} samples")


if __name__ == "__main__":
    main()
