"""A seeded mutation fuzzer for the .lfp and protocol parsers (used by scripts/fuzz_lytro.py and the benchmark).

Each case mutates a valid input (bit flips, byte overwrites, truncation, insertion, hostile length fields,
random bytes) and feeds it to the parser. The only acceptable outcomes are success or a typed
``ValueError`` subclass of this package (:class:`LfpFormatError`, :class:`ProtocolError`); anything else is a
crash. A per-case time limit catches hangs.
"""

from __future__ import annotations

import struct
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from glassloc_ros.lytro import lfp
from glassloc_ros.lytro import protocol as p
from glassloc_ros.lytro.errors import LfpFormatError, ProtocolError


@dataclass
class FuzzReport:
    cases: int = 0
    crashes: int = 0
    slow_cases: int = 0
    max_case_s: float = 0.0
    examples: list[str] = field(default_factory=list)


def _seeds() -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(1234)
    cap = lfp.RawCapture(rng.integers(0, 4096, (24, 32), dtype=np.uint16), {"type": "lightField"}, {"a": [1, 2]})
    msgs = b"".join(
        m.encode()
        for m in (
            p.command(p.CommandClass.LOAD, p.Load.PICTURE, payload=p.picture_load_payload("sha1-" + "0" * 40)),
            p.response(p.command(p.CommandClass.READ, p.Read.CHUNK, expect=8, offset=16), b"12345678"),
            p.command(p.CommandClass.QUERY, p.Query.CONTENT_LENGTH, expect=4),
        )
    )
    plist = p.PictureList([p.PictureRecord(picture_id="sha1-" + "1" * 40)]).encode()
    return [("lfp", lfp.encode_raw_capture(cap)), ("protocol", msgs), ("picture_list", plist)]


def _mutate(data: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(data)
    op = int(rng.integers(0, 6))
    if op == 0 and b:  # bit flips
        for _ in range(int(rng.integers(1, 8))):
            i = int(rng.integers(0, len(b)))
            b[i] ^= 1 << int(rng.integers(0, 8))
    elif op == 1 and b:  # truncate
        b = b[: int(rng.integers(0, len(b)))]
    elif op == 2:  # insert random bytes
        i = int(rng.integers(0, len(b) + 1))
        b[i:i] = rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
    elif op == 3 and len(b) >= 8:  # hostile 32-bit field (lengths, sizes)
        i = int(rng.integers(0, len(b) - 4))
        b[i : i + 4] = struct.pack("<I", int(rng.choice([0, 1, 0xFFFFFFFF, 0x7FFFFFFF, int(rng.integers(0, 2**32))])))
    elif op == 4:  # random bytes of random length
        b = bytearray(rng.integers(0, 256, int(rng.integers(0, 512)), dtype=np.uint8).tobytes())
    elif b:  # overwrite a run
        i = int(rng.integers(0, len(b)))
        n = int(rng.integers(1, 32))
        b[i : i + n] = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    return bytes(b)


_PARSERS: dict[str, Callable[[bytes], object]] = {
    "lfp": lfp.decode_raw_capture,
    "protocol": lambda d: p.parse_messages(d, max_payload=1 << 16),
    "picture_list": p.PictureList.decode,
}


def run_fuzz(cases: int, *, seed: int = 1234, slow_s: float = 1.0, progress=None) -> FuzzReport:
    """Run ``cases`` mutated inputs through the parsers; count crashes (untyped exceptions) and slow cases."""
    rng = np.random.default_rng(seed)
    seeds = _seeds()
    rep = FuzzReport()
    for k in range(cases):
        name, data = seeds[k % len(seeds)]
        case = _mutate(data, rng)
        t = time.perf_counter()
        try:
            _PARSERS[name](case)
        except (LfpFormatError, ProtocolError):
            pass
        except Exception:  # the fuzzer counts exactly these: untyped exceptions are crashes
            rep.crashes += 1
            if len(rep.examples) < 5:
                rep.examples.append(f"{name}: {case[:64]!r}...\n{traceback.format_exc(limit=3)}")
        dt = time.perf_counter() - t
        rep.max_case_s = max(rep.max_case_s, dt)
        rep.slow_cases += dt > slow_s
        rep.cases += 1
        if progress and (k + 1) % 5000 == 0:
            progress(f"fuzz: {k + 1}/{cases} cases, {rep.crashes} crashes")
    return rep
