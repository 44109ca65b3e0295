"""Does the link come up, every time? Consecutive live pairs on loopback as the README runs them
(``bilateral netem``, ``bilateral node remote``, ``bilateral node local``: three processes,
paper-s1's delays), each for ``--duration`` seconds. Prints one JSON line per pair and a total:

    {"pair", "came_up", "local_accepted", "remote_accepted", "local_trips", "remote_trips",
     "local_status", "remote_status", "overhead_seconds"}
    {"pairs", "came_up", "failed"}

A pair *came up* when both nodes finished and each accepted at least 90 % of the data packets
its peer sent in the run. ``overhead_seconds`` is the pair's wall time beyond ``--duration``:
the processes' start-up, the handshake and the writing of the records.

    .venv/bin/python benchmarks/live_pairs.py [--pairs 20] [--duration 5]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bilateral.live.netem import free_udp_ports
from bilateral.live.packets import keygen

CLI = [sys.executable, "-c", "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"]


def one_pair(index: int, duration: float, tmp: Path, key: Path) -> dict:
    lp, rp, bl, br = free_udp_ports(4)
    out = tmp / f"pair{index}"
    netem = subprocess.Popen([*CLI, "netem", "paper-s1", "--local", f"127.0.0.1:{lp}", "--remote", f"127.0.0.1:{rp}",
                              "--bind-local", f"127.0.0.1:{bl}", "--bind-remote", f"127.0.0.1:{br}", "--duration",
                              str(duration + 120)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    nodes = [subprocess.Popen([*CLI, "node", side, "paper-s1", "--bind", f"127.0.0.1:{bind}", "--peer",
                               f"127.0.0.1:{peer}", "--key", str(key), "--out", str(out / side), "--duration",
                               str(duration), "--uncertified"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for side, bind, peer in (("remote", rp, br), ("local", lp, bl))]
    for p in nodes:
        p.wait()
    netem.terminate()
    netem.wait()
    row: dict = {"pair": index}
    summaries = {}
    for side in ("local", "remote"):
        path = out / side / "summary.json"
        summaries[side] = json.loads(path.read_text()) if path.is_file() else None
    ok = all(s is not None for s in summaries.values())
    for side, s in summaries.items():
        row[f"{side}_accepted"] = s["packets"]["received"].get("accepted", 0) if s else None
        row[f"{side}_trips"] = s["watchdog_trips"] if s else None
        row[f"{side}_status"] = s["status"] if s else "no record"
    if ok:
        sent = {side: s["packets"]["sent"] for side, s in summaries.items()}
        ok = (row["local_accepted"] >= 0.9 * duration * 1000 and row["remote_accepted"] >= 0.9 * duration * 1000
              and min(sent.values()) > 0)
        row["overhead_seconds"] = round(time.monotonic() - t0 - duration, 2)
    row["came_up"] = ok
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=5.0)
    args = ap.parse_args()
    failed = []
    with tempfile.TemporaryDirectory() as tmp:
        key = keygen(Path(tmp) / "k.key")
        for i in range(1, args.pairs + 1):
            row = one_pair(i, args.duration, Path(tmp), key)
            print(json.dumps(row), flush=True)
            if not row["came_up"]:
                failed.append(i)
    print(json.dumps({"pairs": args.pairs, "came_up": args.pairs - len(failed), "failed": failed}))


if __name__ == "__main__":
    main()
