"""Whole-process times a new user meets, against the bare interpreter in the same run: ``import
bilateral``, the first ``bilateral run paper-s1 --no-figures --quiet`` of a process, a warm
whole process for paper-s3 without figures, and the first ``bilateral run panda-wall
--no-figures`` (its proven model bounds included when they are not cached yet).

Prints one JSON line per measurement: the best of ``--repeat`` fresh processes [s], and the ratio
to the bare interpreter's start (``python -c pass``).

    .venv/bin/python benchmarks/bench_cold_start.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def best_of(cmd: list[str], repeat: int, cwd: str) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=cwd)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bare = best_of([sys.executable, "-c", "pass"], args.repeat, tmp)
        cli = str(BIN / "bilateral")
        cases = {
            "import bilateral": [sys.executable, "-c", "import bilateral"],
            "bilateral run paper-s1 --no-figures --quiet": [cli, "run", "paper-s1", "--no-figures", "--quiet",
                                                            "--out", f"{tmp}/s1"],
            "bilateral run paper-s3 --no-figures --quiet": [cli, "run", "paper-s3", "--no-figures", "--quiet",
                                                            "--out", f"{tmp}/s3"],
            "bilateral run panda-wall --no-figures --quiet": [cli, "run", "panda-wall", "--no-figures", "--quiet",
                                                              "--out", f"{tmp}/pw"],
        }
        print(json.dumps({"case": "python -c pass", "seconds": round(bare, 4), "ratio_to_bare": 1.0}), flush=True)
        for name, cmd in cases.items():
            s = best_of(cmd, args.repeat, tmp)
            print(json.dumps({"case": name, "seconds": round(s, 4), "ratio_to_bare": round(s / bare, 2)}),
                  flush=True)


if __name__ == "__main__":
    main()
