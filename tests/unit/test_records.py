"""The one record schema (bilateral.io.records): a side record names what an offline run also
records as the offline run does, its rows are laid out once, and every record says what it holds."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bilateral.errors import RecordError
from bilateral.io.records import (
    SIDE_ROW,
    joint_states,
    pair_trajectory,
    read_side_record,
    read_trajectory,
    side_columns,
    side_slices,
    write_side_record,
    write_trajectory,
)
from bilateral.sim.trajectory import Trajectory, position_error, trajectory_columns

#: the slots of a side record an offline run records too (under the same names)
SHARED = ("t", "q", "qd", "position", "tau_cmd", "tau", "force", "observed_energy")
SHAPES = [(2, 3, ("x", "y")), (6, 7, ("x", "y", "z"))]


def _slot_columns(side: str, n: int, axes: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    names = side_columns(side, n, axes)
    return {s: names[sl] for s, sl in side_slices(n, len(axes)).items()}


@pytest.mark.parametrize("n, m, axes", SHAPES)
def test_a_side_record_names_what_an_offline_run_records_as_the_offline_run_does(n, m, axes):
    offline = set(trajectory_columns(n, m, axes))
    for side, dof in (("local", n), ("remote", m)):
        by_slot = _slot_columns(side, dof, axes)
        for slot, names in by_slot.items():
            if slot in SHARED:
                assert set(names) <= offline, (side, slot, names)
            else:  # what only a live side has: never a name an offline run uses otherwise
                assert not set(names) & offline, (side, slot, names)
    assert _slot_columns("local", n, axes)["force"] == tuple(f"operator_f{a}" for a in axes)
    assert _slot_columns("remote", m, axes)["force"] == tuple(f"env_f{a}" for a in axes)
    assert _slot_columns("remote", m, axes)["observed_energy"] == ("observed_energy_remote",)


@pytest.mark.parametrize("n, m, axes", SHAPES)
def test_the_rows_slots_tile_the_row_once_in_the_columns_order(n, m, axes):
    for side, dof in (("local", n), ("remote", m)):
        names = side_columns(side, dof, axes)
        slices = list(side_slices(dof, len(axes)).values())
        assert slices[0].start == 0 and slices[-1].stop == len(names) == SIDE_ROW.size(dof, 0, len(axes))
        assert all(a.stop == b.start for a, b in itertools.pairwise(slices))
        assert len(set(names)) == len(names)
        assert names[side_slices(dof, len(axes))["q"]] == tuple(f"{side}_q{i + 1}" for i in range(dof))


def _summary(side: str, ticks: int) -> dict:
    return {"side": side, "rate": 1000.0, "ticks": ticks, "run_id": "ab" * 16, "scenario": "paper-s1"}


def _write(folder, side: str, n: int = 2, axes=("x", "y"), ticks: int = 7, seed: int = 0):
    rng = np.random.default_rng(seed)
    cols = {c: rng.normal(size=ticks) for c in side_columns(side, n, axes)}
    folder.mkdir(parents=True, exist_ok=True)
    write_side_record(folder, side, cols, _summary(side, ticks))
    (folder / "scenario.toml").write_text("# the scenario the record ran\n")
    return cols


@pytest.mark.parametrize("side, n, axes", [("local", 2, ("x", "y")), ("remote", 7, ("x", "y", "z"))])
def test_a_side_record_reads_back_as_written_and_says_which_side_it_holds(tmp_path, side, n, axes):
    cols = _write(tmp_path / side, side, n, axes)
    summary, back = read_side_record(tmp_path / side)
    assert summary == _summary(side, 7)
    assert list(back) == list(side_columns(side, n, axes))
    assert all(np.array_equal(back[c], cols[c]) for c in cols)
    meta = pq.read_schema(tmp_path / side / "trajectory.parquet").metadata
    assert meta[b"bilateral.record"] == b"side" and meta[b"bilateral.side"] == side.encode()
    assert meta[b"bilateral.schema"] == b"2"
    states = joint_states(back, side)
    assert states.shape == (7, 2 * n) and np.array_equal(states[:, n], cols[f"{side}_qd1"])


def test_a_record_whose_file_holds_another_side_than_its_summary_is_refused(tmp_path):
    _write(tmp_path / "rec", "local")
    (tmp_path / "rec" / "summary.json").write_text(json.dumps(_summary("remote", 7)))
    with pytest.raises(RecordError, match=r"summary\.json says side 'remote', trajectory\.parquet holds the 'local'"):
        read_side_record(tmp_path / "rec")


def test_a_side_record_holds_the_schema_and_nothing_else(tmp_path):
    cols = {c: np.zeros(3) for c in side_columns("local", 2, ("x", "y"))}
    with pytest.raises(ValueError, match=r"missing \['local_damper'\]"):
        write_side_record(tmp_path, "local", {c: v for c, v in cols.items() if c != "local_damper"},
                          _summary("local", 3))
    with pytest.raises(ValueError, match=r"not in the schema \['extra'\]"):
        write_side_record(tmp_path, "local", cols | {"extra": np.zeros(3)}, _summary("local", 3))
    with pytest.raises(ValueError, match="expected side 'local'"):
        write_side_record(tmp_path, "local", cols, _summary("remote", 3))
    assert not (tmp_path / "trajectory.parquet").exists()


def test_a_record_written_before_the_schema_was_one_reads_under_todays_names(tmp_path):
    """Version 1: bare names (``x``, ``q1``, ``peer_x``), a console's page force in ``op_f*``,
    no metadata."""
    ticks, folder = 5, tmp_path / "old"
    folder.mkdir()
    old = {"t": np.arange(ticks) * 1e-3, "q1": np.full(ticks, 0.1), "q2": np.full(ticks, 0.2),
           "qd1": np.zeros(ticks), "qd2": np.zeros(ticks), "x": np.full(ticks, 0.5), "y": np.full(ticks, 0.6),
           "xd": np.zeros(ticks), "yd": np.zeros(ticks), "tau_cmd1": np.ones(ticks), "tau_cmd2": np.ones(ticks),
           "tau1": np.ones(ticks), "tau2": np.ones(ticks), "fx": np.full(ticks, 9.0), "fy": np.full(ticks, 9.0),
           "peer_x": np.full(ticks, 0.4), "peer_y": np.full(ticks, 0.3), "op_fx": np.full(ticks, 2.0),
           "op_fy": np.full(ticks, 3.0), "peer_age": np.full(ticks, 0.1), "link_up": np.ones(ticks),
           "lateness": np.zeros(ticks), "peer_seq": np.arange(ticks, dtype=float)}
    pq.write_table(pa.table(old), folder / "trajectory.parquet")
    (folder / "summary.json").write_text(json.dumps(_summary("local", ticks) | {"operator": "console"}))
    (folder / "scenario.toml").write_text("\n")
    _, cols = read_side_record(folder)
    assert set(cols) == set(side_columns("local", 2, ("x", "y")))
    assert np.all(cols["local_x"] == 0.5) and np.all(cols["local_peer_y"] == 0.3) and np.all(cols["local_q2"] == 0.2)
    assert np.all(cols["operator_fx"] == 2.0) and np.all(cols["operator_fy"] == 3.0)  # the page's, not f*
    assert np.all(np.isnan(cols["local_energy_in"]))  # not recorded then


def test_an_offline_run_is_not_taken_for_a_node_record(tmp_path):
    cols = trajectory_columns(2, 3)
    write_trajectory(Trajectory(cols, np.zeros((4, len(cols)))), tmp_path / "trajectory.parquet")
    assert pq.read_schema(tmp_path / "trajectory.parquet").metadata[b"bilateral.record"] == b"run"
    assert read_trajectory(tmp_path / "trajectory.parquet").columns == cols
    (tmp_path / "summary.json").write_text(json.dumps(_summary("local", 4)))
    (tmp_path / "scenario.toml").write_text("\n")
    with pytest.raises(RecordError, match="an offline run's record"):
        read_side_record(tmp_path)


def test_a_live_pair_joined_tick_by_tick_reads_as_an_offline_run(tmp_path):
    local = _write(tmp_path / "local", "local", 2, seed=1)
    remote = _write(tmp_path / "remote", "remote", 3, seed=2)
    remote = {c: v[:5] for c, v in remote.items()}  # the shorter record sets the common ticks
    pair = pair_trajectory(local, remote)
    assert len(pair) == 5 and np.array_equal(pair.t, local["t"][:5]) and pair.task_axes == ("x", "y")
    expected = np.hypot(local["local_x"][:5] - remote["remote_x"], local["local_y"][:5] - remote["remote_y"])
    assert np.allclose(position_error(pair), expected, rtol=0, atol=1e-15)
    assert np.array_equal(pair.block("remote_q", 3)[:, 2], remote["remote_q3"])
