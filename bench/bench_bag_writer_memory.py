"""What a long recording costs the recorder's memory (BENCHMARKS.md, "The soak"): `BagWriter`
writing `--cycles` cycles of `--topics` 96-byte messages, the process's VmRSS after the first
profile (1476 cycles) and at the end, and the MCAP chunk indexes written between. With
`--flush-every-message` every write ends a chunk, as writing each cycle through to the OS would.

    python bench/bench_bag_writer_memory.py [--cycles 29520] [--topics 12] [--flush-every-message]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from engine_common.bag import BagWriter

WARM = 1476


def rss_kib() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=29_520)
    ap.add_argument("--topics", type=int, default=12)
    ap.add_argument("--flush-every-message", action="store_true")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        w = BagWriter(Path(tmp) / "bag", flush_period_s=0.0 if a.flush_every_message else 1.0)
        names = [f"/t{i}" for i in range(a.topics)]
        for n in names:
            w.add_topic(n, "std_msgs/msg/String")
        data = b"\0" * 96
        rss0 = chunks0 = 0
        for c in range(a.cycles):
            for n in names:
                w.write(n, data, c * 1000)
            if c == WARM:
                rss0, chunks0 = rss_kib(), len(w._mcap._Writer__chunk_indices)
        grown = rss_kib() - rss0
        chunks = len(w._mcap._Writer__chunk_indices) - chunks0
        w.close()
    print(f"{a.cycles} cycles x {a.topics} topics"
          f"{', a chunk per message' if a.flush_every_message else ''}: VmRSS grew {grown} KiB "
          f"from cycle {WARM} to the end, over {chunks} new chunks "
          f"({grown / max(chunks, 1):.2f} KiB per chunk)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
