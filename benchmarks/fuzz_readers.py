"""A short fuzz run of the PLY and PCD readers (hypothesis-driven mutations of valid files).

Every mutated file must either read (a Cloud of finite float64 points) or raise
:class:`laiflow.errors.InputError` whose message is one line and names the file. Anything
else (another exception, a multi-line message, NaN points, a Python warning that would
print beside the CLI's one line) is a finding.

Mutations, drawn by hypothesis from a seed corpus (ascii / binary little and big endian PLY
with faces, ascii / binary / binary_compressed PCD): truncation, byte flips, byte
insertion and deletion, header-line edits (counts, types, formats swapped for other
valid-looking words) and splices of two files.

    .venv/bin/python benchmarks/fuzz_readers.py --examples 3000 --seed 0

Prints the counts per outcome and every finding (at most one per distinct message).
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import seed as hyp_seed
from hypothesis import strategies as st

from laiflow.cloud import Cloud
from laiflow.errors import InputError
from laiflow.io import read, write
from laiflow.io.pcd import write_pcd

logging.disable(logging.WARNING)

HEADER_WORDS = [
    b"float",
    b"double",
    b"uchar",
    b"int",
    b"list",
    b"vertex",
    b"face",
    b"ascii",
    b"binary",
    b"binary_little_endian",
    b"binary_big_endian",
    b"binary_compressed",
    b"0",
    b"1",
    b"-1",
    b"4294967295",
    b"99999999999",
    b"x",
    b"nan",
    b"F",
    b"U",
    b"I",
    b"8",
    b"2",
    b"end_header",
    b"DATA",
]


def corpus(rng: np.random.Generator) -> list[tuple[str, bytes]]:
    """Valid seed files: (extension, bytes)."""
    n = 40
    pts = rng.normal(size=(n, 3))
    cloud = Cloud.from_input(pts, colors=rng.random((n, 3)), fields={"intensity": rng.random(n).astype(np.float32)})
    files: list[tuple[str, bytes]] = []
    with tempfile.TemporaryDirectory() as d:
        p = Path(d)
        write(cloud, p / "a.ply")
        files.append(("ply", (p / "a.ply").read_bytes()))
        for kind in ("ascii", "binary"):
            write_pcd(cloud, p / f"{kind}.pcd", data=kind)
            files.append(("pcd", (p / f"{kind}.pcd").read_bytes()))
    head = (
        "ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\n"
        "property list uchar int vertex_indices\nend_header\n"
    )
    asc = (
        head.format(fmt="ascii", n=n).encode()
        + b"".join(f"{a:.5f} {b:.5f} {c:.5f} 1 2 3\n".encode() for a, b, c in pts)
        + b"3 0 1 2\n4 0 1 2 3\n"
    )
    files.append(("ply", asc))
    for fmt, bo in (("binary_little_endian", "<"), ("binary_big_endian", ">")):
        v = np.zeros(
            n, dtype=[("x", bo + "f4"), ("y", bo + "f4"), ("z", bo + "f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")]
        )
        v["x"], v["y"], v["z"] = pts.T
        faces = np.array([3], "u1").tobytes() + np.array([0, 1, 2], bo + "i4").tobytes()
        faces += np.array([4], "u1").tobytes() + np.array([0, 1, 2, 3], bo + "i4").tobytes()
        files.append(("ply", head.format(fmt=fmt, n=n).encode() + v.tobytes() + faces))
    # binary_compressed PCD by hand (LZF literal runs only: valid liblzf output)
    raw = b"".join(np.ascontiguousarray(pts[:, k], "<f4").tobytes() for k in range(3))
    lzf = b"".join(bytes([len(raw[i : i + 32]) - 1]) + raw[i : i + 32] for i in range(0, len(raw), 32))
    hdr = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA binary_compressed\n"
    )
    files.append(("pcd", hdr.encode() + np.array([len(lzf), len(raw)], "<u4").tobytes() + lzf))
    return files


@st.composite
def mutated(draw, files: list[tuple[str, bytes]]) -> tuple[str, bytes]:
    ext, data = draw(st.sampled_from(files))
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "flip", "insert", "delete", "word", "splice", "count"]))
        if not b:
            break
        i = draw(st.integers(0, len(b) - 1))
        if op == "truncate":
            del b[i:]
        elif op == "flip":
            b[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "insert":
            b[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del b[i : i + draw(st.integers(1, 16))]
        elif op == "word":  # replace a header word by another plausible one
            words = [m.span() for m in re.finditer(rb"[A-Za-z_0-9.\-]+", bytes(b[:400]))]
            if words:
                s, e = draw(st.sampled_from(words))
                b[s:e] = draw(st.sampled_from(HEADER_WORDS))
        elif op == "count":  # change a number in the header
            nums = [m.span() for m in re.finditer(rb"\b\d+\b", bytes(b[:400]))]
            if nums:
                s, e = draw(st.sampled_from(nums))
                b[s:e] = str(draw(st.sampled_from([0, 1, 2, 3, 39, 41, 80, 2**31, 2**32 + 40]))).encode()
        else:
            _, other = draw(st.sampled_from(files))
            j = draw(st.integers(0, len(other)))
            b = b[:i] + bytearray(other[j:])
    return ext, bytes(b)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    files = corpus(np.random.default_rng(a.seed))
    counts = {"read": 0, "input_error": 0, "finding": 0}
    findings: dict[str, str] = {}
    slowest = [0.0, ""]
    tmp = Path(tempfile.mkdtemp(prefix="laiflow-fuzz-"))

    @hyp_seed(a.seed)
    @settings(
        max_examples=a.examples,
        deadline=None,
        database=None,
        derandomize=False,
        suppress_health_check=list(HealthCheck),
    )
    @given(case=mutated(files))
    def one(case: tuple[str, bytes]) -> None:
        ext, data = case
        path = tmp / f"fuzz.{ext}"
        path.write_bytes(data)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                cloud = read(path)
            for w in caught:  # would print on stderr beside the CLI's one line
                findings.setdefault(
                    f"{w.category.__name__} at {Path(w.filename).name}:{w.lineno}: {w.message}", data[:200].hex()
                )
            if caught:
                counts["finding"] += 1
                return
            ok = np.isfinite(cloud.points).all() and cloud.points.dtype == np.float64 and len(cloud) > 0
            key = "read" if ok else "finding"
            if not ok:
                findings.setdefault("non-finite or empty cloud", data[:200].hex())
        except InputError as exc:
            msg = str(exc)
            good = "\n" not in msg and msg.startswith(str(path))
            key = "input_error" if good else "finding"
            if not good:
                findings.setdefault(f"badly formed InputError: {msg[:120]!r}", data[:200].hex())
        except Exception as exc:
            key = "finding"
            findings.setdefault(f"{type(exc).__name__}: {str(exc)[:120]}", data[:200].hex())
        dt = time.perf_counter() - t0
        if dt > slowest[0]:
            slowest[:] = [dt, ext]
        counts[key] += 1

    t = time.perf_counter()
    one()
    total = time.perf_counter() - t
    print(
        f"{sum(counts.values())} mutated files in {total:.1f} s (seed {a.seed}): "
        f"{counts['read']} read, {counts['input_error']} one-line InputError, {counts['finding']} findings; "
        f"slowest read {slowest[0] * 1000:.1f} ms ({slowest[1]})"
    )
    for msg, head in findings.items():
        print(f"FINDING {msg}\n  first bytes: {head}")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
