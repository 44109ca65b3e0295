"""Tick lateness of two live nodes at 1 kHz with the network emulator between them, all three
processes on this machine (paper-s1's delays), and how far the live run is from the offline
one. Prints one JSON line per node and one for the comparison:

    {"side", "ticks", "lateness_p50_us", "lateness_p99_us", "lateness_max_us",
     "missed_deadlines", "accepted", "stale", "watchdog_trips"}
    {"offline", "max_dx_live_vs_offline" [m], "final_dx_live_vs_offline" [m]}   (twice: the
        offline run with the continuous delay line, and with the network channel, its twin)
    {"mean_extra_age" [s]}

``mean_extra_age`` is the mean age of the packet a tick used minus the profile's delay at its
send time: what the live loop adds to the channel (the wait for the next tick, the relay).

    .venv/bin/python benchmarks/bench_live.py [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bilateral.config.scenario import load_scenario
from bilateral.io.records import read_side_record
from bilateral.live.netem import free_udp_ports
from bilateral.live.packets import keygen
from bilateral.model.channel import evaluate_delay
from bilateral.sim.run import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    cli = [sys.executable, "-c", "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"]
    lp, rp, bl, br = free_udp_ports(4)
    with tempfile.TemporaryDirectory() as tmp:
        key = keygen(Path(tmp) / "k.key")
        netem = subprocess.Popen([*cli, "netem", "paper-s1", "--local", f"127.0.0.1:{lp}", "--remote",
                                  f"127.0.0.1:{rp}", "--bind-local", f"127.0.0.1:{bl}", "--bind-remote",
                                  f"127.0.0.1:{br}", "--duration", str(args.duration + 40)],
                                 stdout=subprocess.DEVNULL)
        nodes = [subprocess.Popen([*cli, "node", side, "paper-s1", "--bind", f"127.0.0.1:{bind}", "--peer",
                                   f"127.0.0.1:{peer}", "--key", str(key), "--out", f"{tmp}/{side}", "--duration",
                                   str(args.duration), "--uncertified"], stdout=subprocess.DEVNULL)
                 for side, bind, peer in (("remote", rp, br), ("local", lp, bl))]
        for p in nodes:
            p.wait()
        netem.terminate()
        netem.wait()
        tables = {}
        for side in ("local", "remote"):
            s = json.loads(Path(f"{tmp}/{side}/summary.json").read_text())
            tables[side] = read_side_record(Path(f"{tmp}/{side}"))[1]
            received = s["packets"]["received"]
            print(json.dumps({"side": side, "ticks": s["ticks"], "lateness_p50_us": s["lateness"]["p50"] * 1e6,
                              "lateness_p99_us": s["lateness"]["p99"] * 1e6,
                              "lateness_max_us": s["lateness"]["max"] * 1e6,
                              "missed_deadlines": s["missed_deadlines"], "accepted": received.get("accepted", 0),
                              "stale": received.get("stale", 0), "watchdog_trips": s["watchdog_trips"]}))
    sc = load_scenario("paper-s1").with_duration(args.duration)
    lt, rt = tables["local"], tables["remote"]
    net = {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}}
    twin = sc.with_changes({"channel.forward": net, "channel.backward": net})
    for name, offline in (("delay line", sc), ("network channel", twin)):
        off = simulate(offline, progress=False).trajectory
        rows = np.arange(len(off.t)) * 10
        live = np.stack([lt["local_x"][rows], lt["local_y"][rows], rt["remote_x"][rows], rt["remote_y"][rows]], axis=1)
        ref = np.stack([off["local_x"], off["local_y"], off["remote_x"], off["remote_y"]], axis=1)
        dx = np.abs(live - ref).max(axis=1)
        print(json.dumps({"offline": name, "max_dx_live_vs_offline": float(dx.max()),
                          "final_dx_live_vs_offline": float(dx[-1])}))
    used = ~np.isnan(lt["local_peer_age"])
    sent = lt["t"][used] - lt["local_peer_age"][used]
    extra = lt["local_peer_age"][used] - evaluate_delay(sc.backward, sent)
    print(json.dumps({"mean_extra_age": float(extra.mean())}))


if __name__ == "__main__":
    main()
