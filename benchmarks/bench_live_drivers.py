"""Tick lateness and packet ages of live node pairs per robot driver, through the emulator on loopback.

Each case is a real pair (``bilateral node remote``, ``bilateral node local``) through
``bilateral netem`` (the scenario's delays, 0.1 + 0.1 sin t both ways), all on loopback, for
``--duration`` seconds:

    simulated  paper-s1     (the baseline of paper-s1)
    simulated  panda-wall   (the baseline of mujoco)
    mujoco     panda-wall   the remote Panda on MuJoCo (``--driver mujoco``)
    simulated  haptic-fr3   (the baseline of franka; controller.phi as for franka)
    franka     haptic-fr3   the remote node drives franky-sim (a MuJoCo FR3 speaking the libfranka
                            protocol, started here on a free 127.0.0.x) in 1 kHz torque control

Each case reads both sides' ``summary.json`` (and ``trajectory.parquet``) and prints one JSON line
per side as it finishes; at the end a Markdown table: driver, scenario, side, rate, tick lateness
p50 / p99 / max [us], missed deadlines, the age of the packets the side used p50 / p99 / max [ms]
(the direction into that side: forward into the remote, backward into the local), the part of
that age beyond the profile's delay at the send time (what the relay and the loop's hold add)
p99 / max [ms], watchdog trips, status, and the side's lateness p99 as a ratio to the same side of
the simulated driver on the same scenario, run in this process.

franky-sim runs slower than real time and paces the remote node (each torque write waits for the
robot's next cycle): that node's ``--duration`` is counted in the robot's ticks, the local node
runs until the remote one says bye (its own ``--duration``: 3x the remote's + 10 s; a slower
simulator shows as the remote's status ``peer_stopped``), and the summary's lateness of the
paced node is how far its loop is behind the nominal 1 kHz schedule on the monotonic clock (it
grows over the run: marked † in the table). For it a second table gives the robot's view:
``robot_time`` [s] (the robot's own clock over the control), ``robot_cycles_lost`` (robot cycles
beyond one per control tick and the stop's torque ramp: the cycles the robot missed),
``wall_seconds`` and ``robot_speed`` (robot time / wall time), and the wall time of one tick
p50 / p99 / max [us].

    .venv/bin/python benchmarks/bench_live_drivers.py [--duration 10] [--cases all] [--repeat 1] [--keep DIR]

Every process started (emulator, nodes, franky-sim) is ended at the end of its case, also on an
error or Ctrl-C; a node that fails is reported with its exit code and stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bilateral.config.scenario import load_scenario
from bilateral.io.records import read_side_record
from bilateral.io.writers import write_scenario
from bilateral.live.netem import free_loopback_host, free_udp_ports
from bilateral.live.packets import keygen
from bilateral.model.channel import evaluate_delay

CLI = [sys.executable, "-c", "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"]
SIDES = ("local", "remote")
#: the local node's duration against franky-sim, in units of the remote's (robot) duration, + 10 s:
#: enough for a simulator at 1/3 of real time or faster (0.3-0.8x measured here)
FRANKA_LOCAL_FACTOR = 3.0
FR3_PHI = 150.0  # N/m: tests/live/test_live_franka.py's coupling (franky-sim's FR3 is more sluggish than its URDF)


@dataclass(frozen=True)
class Case:
    driver: str  # the remote node's driver (the local side is always simulated)
    scenario: str

    @property
    def name(self) -> str:
        return f"{self.driver}/{self.scenario}"


CASES = {c.name: c for c in (Case("simulated", "paper-s1"), Case("simulated", "panda-wall"),
                             Case("mujoco", "panda-wall"), Case("simulated", "haptic-fr3"),
                             Case("franka", "haptic-fr3"))}


def _node_options() -> list[str]:
    """``--uncertified``: a node refuses a scenario whose sampled loop is not certified at its
    rate, and the benchmark's scenarios are not (the record says so)."""
    return ["--uncertified"]


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    """A process in its own session (so that its group, and only it, can be ended), its output
    to ``log``."""
    with open(log, "w") as f:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)


def _end(procs: list[subprocess.Popen]) -> None:
    """SIGTERM to each process group still running, SIGKILL after 10 s."""
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + 10.0
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _start_franky_sim(folder: Path, procs: list[subprocess.Popen]) -> str:
    host = free_loopback_host(1337)
    exe = Path(sys.executable).parent / "franky-sim"
    log = folder / "franky-sim.log"
    sim = _start([str(exe), "-s", "mujoco", "--hostname", host], log)
    procs.append(sim)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((host, 1337)) == 0:
                return host
        if sim.poll() is not None:
            raise RuntimeError(f"franky-sim exited ({sim.returncode}): {log.read_text()[-2000:]}")
        time.sleep(0.2)
    raise RuntimeError(f"franky-sim did not listen on {host}:1337 within 60 s")


def _scenario_file(case: Case, folder: Path, host: str | None) -> tuple[str, object]:
    """The scenario the pair runs (a name, or a file written here for haptic-fr3) and its object."""
    if case.scenario != "haptic-fr3":
        return case.scenario, load_scenario(case.scenario)
    changes: dict = {"controller.phi": FR3_PHI}
    if case.driver == "franka":
        changes["remote.driver"] = {"kind": "franka", "host": host}
    sc = load_scenario("haptic-fr3").with_changes(changes)
    path = folder / "haptic-fr3.toml"
    write_scenario(sc, path)
    return str(path), sc


def _side_row(case: Case, side: str, folder: Path, sc) -> dict:
    s = json.loads((folder / "summary.json").read_text())
    _, record = read_side_record(folder)
    cols = {"t": record["t"], "lateness": record[f"{side}_lateness"], "peer_age": record[f"{side}_peer_age"]}
    h = 1.0 / s["rate"]
    age = s["peer_age"] or {}
    row = {"driver": s["driver"]["kind"], "scenario": case.scenario, "side": side, "rate": s["rate"],
           "ticks": s["ticks"], "scheduling": s["scheduling"],
           "lateness_p50_us": s["lateness"]["p50"] * 1e6, "lateness_p99_us": s["lateness"]["p99"] * 1e6,
           "lateness_max_us": s["lateness"]["max"] * 1e6, "missed_deadlines": s["missed_deadlines"],
           "age_direction": "forward" if side == "remote" else "backward",
           "age_p50_ms": age.get("p50", np.nan) * 1e3, "age_p99_ms": age.get("p99", np.nan) * 1e3,
           "age_max_ms": age.get("max", np.nan) * 1e3}
    # the age beyond the profile's delay at the packet's send time: the send time on the common
    # clock is (now - start) - age, and now - start = the tick's schedule (t) + its lateness
    used = np.isfinite(cols["peer_age"])
    if used.any():
        sent = cols["t"][used] + cols["lateness"][used] - cols["peer_age"][used]
        channel = sc.forward if side == "remote" else sc.backward
        extra = cols["peer_age"][used] - evaluate_delay(channel, sent)
        row.update(extra_age_p50_ms=float(np.percentile(extra, 50)) * 1e3,
                   extra_age_p99_ms=float(np.percentile(extra, 99)) * 1e3, extra_age_max_ms=float(extra.max()) * 1e3)
    else:
        row.update(extra_age_p50_ms=np.nan, extra_age_p99_ms=np.nan, extra_age_max_ms=np.nan)
    row.update(watchdog_trips=s["watchdog_trips"], too_old_ticks=s["too_old_ticks"],
               accepted=s["packets"]["received"].get("accepted", 0), status=s["status"])
    if "robot_time" in s["driver"]:  # paced by the robot: its own clock, and the loop's wall time per tick
        late = cols["lateness"]
        wall = float(late[-1] + (len(late) - 1) * h)  # the last tick's instant after the first's
        period = np.diff(late) + h
        # the stop ramps the last torque to zero at the rate limit: those cycles are the robot's too
        n = len([c for c in record if c.startswith(f"{side}_tau_cmd")])
        tau_last = np.array([record[f"{side}_tau{j}"][-1] for j in range(1, n + 1)])
        ramp = int(np.ceil(np.abs(tau_last).max() / (s["driver"]["torque_rate_limit"] * h)))
        row.update(robot_time=s["driver"]["robot_time"], stop_ramp_cycles=ramp,
                   robot_cycles_lost=round(s["driver"]["robot_time"] / h) - (s["ticks"] - 1) - ramp,
                   wall_seconds=wall, robot_speed=s["driver"]["robot_time"] / wall if wall > 0 else np.nan,
                   wall_tick_p50_us=float(np.percentile(period, 50)) * 1e6,
                   wall_tick_p99_us=float(np.percentile(period, 99)) * 1e6, wall_tick_max_us=float(period.max()) * 1e6,
                   driver_errors=s["driver"]["errors"], driver_error=s["driver"]["error"])
    return row


def run_case(case: Case, duration: float, tmp: Path, key: Path, options: list[str]) -> list[dict]:
    """One pair of ``case`` through the emulator; one row per side (or a failure row)."""
    folder = tmp / case.name.replace("/", "-")
    folder.mkdir(parents=True)
    procs: list[subprocess.Popen] = []
    nodes: dict[str, subprocess.Popen] = {}
    load0 = os.getloadavg()
    t0 = time.monotonic()
    error = None
    sc = None
    timed_out: list[str] = []
    try:
        host = _start_franky_sim(folder, procs) if case.driver == "franka" else None
        scenario, sc = _scenario_file(case, folder, host)
        # franky-sim runs slower than real time: the remote node's duration is in robot ticks, the
        # local one runs until its bye, at most FRANKA_LOCAL_FACTOR times as long (not longer: a
        # node fills its whole record after the handshake, in the last 50 ms before the start, and
        # a record for minutes makes its first ticks late by tens of ms on this machine)
        paced = case.driver == "franka"
        durations = {"remote": duration, "local": FRANKA_LOCAL_FACTOR * duration + 10.0 if paced else duration}
        timeout = durations["local"] + 120.0
        lp, rp, bl, br = free_udp_ports(4)
        procs.append(_start([*CLI, "netem", scenario, "--local", f"127.0.0.1:{lp}", "--remote", f"127.0.0.1:{rp}",
                             "--bind-local", f"127.0.0.1:{bl}", "--bind-remote", f"127.0.0.1:{br}",
                             "--duration", str(timeout + 60.0)], folder / "netem.log"))
        for side, bind, peer in (("remote", rp, br), ("local", lp, bl)):
            driver = ["--driver", case.driver] if side == "remote" and not paced else []
            nodes[side] = _start([*CLI, "node", side, scenario, "--bind", f"127.0.0.1:{bind}", "--peer",
                                  f"127.0.0.1:{peer}", "--key", str(key), "--out", str(folder / side), "--duration",
                                  str(durations[side]), *driver, *options], folder / f"{side}.log")
            procs.append(nodes[side])
        deadline = time.monotonic() + timeout
        for side, p in nodes.items():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                timed_out.append(side)
    except Exception as exc:  # noqa: BLE001 - reported as the case's failure, the next case runs
        error = f"{type(exc).__name__}: {exc}"
    finally:
        _end(procs)
    wall = time.monotonic() - t0
    load1 = os.getloadavg()
    rows = []
    for side in SIDES:
        p = nodes.get(side)
        summary = folder / side / "summary.json"
        if sc is None or not summary.is_file():
            log = (folder / f"{side}.log").read_text() if (folder / f"{side}.log").is_file() else ""
            rows.append({"driver": case.driver if side == "remote" else "simulated", "scenario": case.scenario,
                         "side": side, "status": "no record" + (" (timed out)" if side in timed_out else ""),
                         "returncode": None if p is None else p.returncode,
                         "error": error, "stderr": log[-3000:]})
            continue
        row = _side_row(case, side, folder / side, sc)
        row["returncode"] = p.returncode
        if side in timed_out:
            row["status"] += " (ended by the benchmark's timeout)"
        if p.returncode != 0:
            row["stderr"] = (folder / f"{side}.log").read_text()[-3000:]
        rows.append(row)
    for row in rows:
        row.update(case=case.name, case_wall_seconds=round(wall, 1), load_before=[round(v, 2) for v in load0],
                   load_after=[round(v, 2) for v in load1])
    return rows


def _fmt(v, digits=1) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def _ratio_rows(rows: list[dict]) -> list[dict]:
    """Each side's lateness p99 as a ratio to the same side of the simulated driver on the same
    scenario in the same repeat (its baseline, run just before it in this process)."""
    base = {(r["repeat"], r["scenario"], r["side"]): r["lateness_p99_us"] for r in rows
            if r["case"].startswith("simulated/") and "lateness_p99_us" in r}
    for r in rows:
        b = base.get((r["repeat"], r["scenario"], r["side"]))
        r["p99_ratio"] = r["lateness_p99_us"] / b if b and "lateness_p99_us" in r else np.nan
    return rows


def table(rows: list[dict]) -> str:
    """The Markdown tables: every side, with its lateness p99 as a ratio to its baseline
    (:func:`_ratio_rows`); with repeats, the medians over them; then the robot-paced sides in
    the robot's time."""
    rows = _ratio_rows(rows)
    head = ("| # | driver | scenario | side | rate [Hz] | lateness p50 / p99 / max [µs] | missed deadlines "
            "| packet age (into the side) p50 / p99 / max [ms] | beyond the profile p99 / max [ms] | watchdog trips "
            "| status | lateness p99 / simulated's |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        if "lateness_p99_us" not in r:
            lines.append(f"| {r['repeat'] + 1} | {r['driver']} | {r['scenario']} | {r['side']} | – | – | – | – | – | "
                         f"– | {r['status']} (exit {r['returncode']}) | – |")
            continue
        mark = " †" if "robot_time" in r else ""
        lines.append(
            f"| {r['repeat'] + 1} | {r['driver']} | {r['scenario']} | {r['side']} | {r['rate']:g} | "
            f"{_fmt(r['lateness_p50_us'], 2)} / {_fmt(r['lateness_p99_us'])} / {_fmt(r['lateness_max_us'])}{mark} | "
            f"{r['missed_deadlines']} of {r['ticks']}{mark} | {r['age_direction']}: {_fmt(r['age_p50_ms'])} / "
            f"{_fmt(r['age_p99_ms'])} / {_fmt(r['age_max_ms'])} | {_fmt(r['extra_age_p99_ms'], 2)} / "
            f"{_fmt(r['extra_age_max_ms'], 2)} | {r['watchdog_trips']} | {r['status']} | "
            f"{_fmt(r['p99_ratio'], 2)}{mark} |")
    repeats = sorted({r["repeat"] for r in rows})
    if len(repeats) > 1:
        lines += ["", f"Median over the {len(repeats)} repeats (max: the largest of them):", "",
                  "| driver | scenario | side | lateness p99 [µs] | lateness max [µs] | missed deadlines | "
                  "beyond the profile p99 [ms] | watchdog trips (sum) | lateness p99 / simulated's |",
                  "|---|---|---|---|---|---|---|---|---|"]
        seen = []
        for r in rows:
            if (r["case"], r["side"]) not in seen:
                seen.append((r["case"], r["side"]))
        for case, side in seen:
            group = [r for r in rows if r["case"] == case and r["side"] == side and "lateness_p99_us" in r]
            if not group:
                continue
            g0 = group[0]
            mark = " †" if "robot_time" in g0 else ""
            med = {k: float(np.median([r[k] for r in group])) for k in
                   ("lateness_p99_us", "missed_deadlines", "extra_age_p99_ms", "p99_ratio")}
            lines.append(f"| {g0['driver']} | {g0['scenario']} | {side} | {_fmt(med['lateness_p99_us'])}{mark} | "
                         f"{_fmt(max(r['lateness_max_us'] for r in group))}{mark} | "
                         f"{_fmt(med['missed_deadlines'], 0)}{mark} | {_fmt(med['extra_age_p99_ms'], 2)} | "
                         f"{sum(r['watchdog_trips'] for r in group)} | {_fmt(med['p99_ratio'], 2)}{mark} |")
    paced = [r for r in rows if "robot_time" in r]
    if paced:
        lines += ["", "† paced by the robot: behind the nominal schedule on the monotonic clock; in the robot's time:",
                  "", "| # | driver | scenario | side | control ticks | robot time [s] | robot cycles lost "
                  "| wall time [s] | robot speed | wall time per tick p50 / p99 / max [µs] | driver errors |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in paced:
            lines.append(f"| {r['repeat'] + 1} | {r['driver']} | {r['scenario']} | {r['side']} | {r['ticks'] - 1} | "
                         f"{_fmt(r['robot_time'], 3)} | {r['robot_cycles_lost']} | {_fmt(r['wall_seconds'], 2)} | "
                         f"{_fmt(r['robot_speed'], 2)} | {_fmt(r['wall_tick_p50_us'])} / "
                         f"{_fmt(r['wall_tick_p99_us'])} / {_fmt(r['wall_tick_max_us'])} | {r['driver_errors']} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0,
                    help="seconds per pair (the franka case: robot seconds) (default 10)")
    ap.add_argument("--cases", default="all",
                    help=f"comma-separated, of {', '.join(CASES)} (default all); a driver's baseline is added")
    ap.add_argument("--repeat", type=int, default=1, help="run the set of cases this many times, interleaved")
    ap.add_argument("--keep", type=Path, default=None,
                    help="write the records and logs under this new folder (default: a temporary one, removed)")
    args = ap.parse_args()

    def _terminated(signum, frame):
        raise SystemExit(128 + signum)  # unwinds through each case's cleanup

    # a stop by SIGTERM, or SIGINT even where a shell's background job ignores it, ends the
    # processes of the running case
    signal.signal(signal.SIGTERM, _terminated)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    names = list(CASES) if args.cases == "all" else [n.strip() for n in args.cases.split(",")]
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; expected of {list(CASES)}")
    for n in list(names):  # each driver's baseline, the simulated driver on its scenario, runs first
        base = f"simulated/{CASES[n].scenario}"
        if base not in names:
            names.insert(names.index(n), base)
    rows: list[dict] = []
    options = _node_options()
    print(json.dumps({"uptime_load": [round(v, 2) for v in os.getloadavg()], "cpus": os.cpu_count(),
                      "duration": args.duration, "cases": names, "node_options": options}), flush=True)
    if args.keep is not None:
        args.keep.mkdir(parents=True)  # a new folder: never mixed with an earlier run's records
    with (contextlib.nullcontext(str(args.keep)) if args.keep else tempfile.TemporaryDirectory()) as tmp:
        key = keygen(Path(tmp) / "k.key")
        for i in range(args.repeat):
            for n in names:
                for row in run_case(CASES[n], args.duration, Path(tmp) / f"run{i}", key, options):
                    row["repeat"] = i
                    print(json.dumps(row, default=float), flush=True)
                    rows.append(row)
    print()
    print(table(rows))


if __name__ == "__main__":
    main()
