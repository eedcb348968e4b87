"""The public Python API (issue 13 item 1): run, load_run, load_sweep, tiny_scene."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import sgcp_des as sd
from sgcp_des.config import ScenarioError

# three CAVs in a row and one 300 m away: a small, deterministic SGCP scene
POSITIONS = [[0.0, 0.0], [15.0, 3.5], [30.0, 0.0], [300.0, 0.0]]


def test_tiny_scene_is_a_validated_static_scenario():
    sc = sd.tiny_scene(POSITIONS, method="nc", duration_s=0.5, protocol__n_max=2)
    assert sc.mobility.kind == "static"
    assert sc.sim.method == "nc" and sc.sim.duration_s == 0.5
    assert sc.protocol.n_max == 2
    assert sc.mobility.positions == POSITIONS
    with pytest.raises(ScenarioError, match="protocol.no_such_key"):
        sd.tiny_scene(POSITIONS, protocol__no_such_key=1)


def test_run_in_memory_returns_metrics_and_tables(tmp_path):
    sc = sd.tiny_scene(POSITIONS, method="beacons", duration_s=0.5)
    res = sd.run(sc)
    assert res.path is None and res.method == "beacons" and res.seed == 1
    assert isinstance(res.metrics, dict) and res.metrics
    tx = res.tables["transmissions"]
    assert isinstance(tx, pd.DataFrame) and len(tx) > 0
    # every radio of the scene transmitted (periodic beacons over 0.5 s)
    assert set(np.unique(tx["tx"])) == {0, 1, 2, 3}
    # nothing was written anywhere
    assert not any(tmp_path.iterdir())


def test_run_overrides_and_same_seed_identical():
    sc = sd.tiny_scene(POSITIONS, method="beacons", duration_s=0.5)
    a = sd.run(sc, seed=3)
    b = sd.run(sc, set={"sim.seed": 3})
    assert a.seed == b.seed == 3
    for name in a.tables:
        pd.testing.assert_frame_equal(a.tables[name], b.tables[name])
    c = sd.run(sc, seed=4)
    assert not a.tables["receptions"].equals(c.tables["receptions"])


def test_run_with_out_writes_the_same_as_in_memory(tmp_path):
    sc = sd.tiny_scene(POSITIONS, method="beacons", duration_s=0.5)
    mem = sd.run(sc)
    disk = sd.run(sc, out=tmp_path / "r")
    assert disk.path == tmp_path / "r"
    assert (disk.path / "metrics.json").is_file()
    again = sd.load_run(disk.path)
    assert set(again.tables) == set(disk.tables)
    for name, df in mem.tables.items():
        pd.testing.assert_frame_equal(again.tables[name].reset_index(drop=True),
                                      df.reset_index(drop=True), check_dtype=False,
                                      check_categorical=False, obj=name)
    assert again.scenario["sim"]["method"] == "beacons"
    json.dumps(again.metrics)  # strict JSON


def test_run_from_nested_dict_and_bad_input():
    res = sd.run({"mobility": {"kind": "static", "positions": POSITIONS}},
                 method="beacons", duration_s=0.3)
    assert len(res.tables["transmissions"]) > 0
    with pytest.raises(ScenarioError, match="sim.duration_s"):
        sd.run(None, duration_s=-1.0)


def test_load_run_and_load_sweep_reject_foreign_folders(tmp_path):
    (tmp_path / "thesis.tex").write_text("x")
    with pytest.raises(ValueError):
        sd.load_run(tmp_path)
    with pytest.raises(ValueError):
        sd.load_sweep(tmp_path)
    assert (tmp_path / "thesis.tex").read_text() == "x"


def test_load_sweep_rebuilds_results_from_runs(tmp_path):
    sc = sd.tiny_scene(POSITIONS, method="beacons", duration_s=0.3)
    (tmp_path / "runs").mkdir()
    for seed in (1, 2):
        sd.run(sc, seed=seed, out=tmp_path / "runs" / f"{seed:020x}")
    sw = sd.load_sweep(tmp_path)
    assert sorted(sw.results["seed"]) == [1, 2]
    assert set(sw.results["method"]) == {"beacons"}
    runs = list(sw.runs())
    assert [r.seed for r in runs] == [1, 2]
    assert sw.run(sw.run_ids()[0]).seed == 1


# --------------------------------------------------------------------------- tables


def _drop_cause_checks(res: sd.RunResult) -> pd.DataFrame:
    """Invariants of messages.drop_cause against the other tables of the same run."""
    from sgcp_des.radio.mac import DROP_CAUSES
    from sgcp_des.trace import CATEGORIES

    msg = res.tables["messages"]
    assert list(msg["drop_cause"].cat.categories) == list(CATEGORIES["drop_cause"])
    assert set(DROP_CAUSES) == set(CATEGORIES["drop_cause"])
    delivered = np.isfinite(msg["t_delivered_us"].to_numpy())
    # "delivered" exactly for the rows with a delivery time
    assert ((msg["drop_cause"] == "delivered").to_numpy() == delivered).all()
    # the deadline is the packet's: after creation, and `late` compares against it
    assert (msg["deadline_us"] > msg["t_created_us"]).all()
    late = delivered & (msg["t_delivered_us"].to_numpy() > msg["deadline_us"].to_numpy())
    assert (msg["late"].to_numpy() == late).all()
    return msg


def test_drop_cause_radio_losses_match_the_last_reception():
    # beacons on a tiny scene: no MAC drops, so every lost row is a radio loss whose cause is
    # the one of the last (TB, receiver) pair of that message at that receiver
    # (seed 6: a realization with several radio losses; they are rare in this scene)
    sc = sd.tiny_scene(POSITIONS + [[10.0, 0.0], [20.0, 0.0], [5.0, 3.0]], method="beacons",
                       duration_s=1.0, sim__warmup_s=0.2, phy__subchannels=2, seed=6)
    res = sd.run(sc)
    msg = _drop_cause_checks(res)
    rec = res.tables["receptions"].sort_values("t_us", kind="stable")
    last = rec.groupby(["msg_id", "rx"], observed=True).tail(1).set_index(["msg_id", "rx"])
    lost = msg[msg["drop_cause"] != "delivered"].set_index(["msg_id", "dst"])
    assert len(lost) > 0, "the scene should lose some beacons (2 subchannels, 7 radios)"
    radio = lost[~lost["drop_cause"].isin(["end_of_run", "not_received"])]
    assert len(radio) > 0
    want = last.loc[radio.index, "cause"].astype(str).to_numpy()
    assert (radio["drop_cause"].astype(str).to_numpy() == want).all()
    # end_of_run: created within the last packet deadline of the run
    eor = msg[msg["drop_cause"] == "end_of_run"]
    end_us = (0.2 + 1.0) * 1e6
    assert (eor["deadline_us"] > end_us - 1).all()


def test_drop_cause_deadline_counts_match_the_mac_counter():
    res = sd.run(sd.tiny_scene(POSITIONS, method="sgcp", duration_s=0.5,
                               protocol__bytes_per_point=2000))
    msg = _drop_cause_checks(res)
    per_msg = msg.groupby("msg_id", observed=True)["drop_cause"].first().astype(str)
    mac = res.metrics["radio"]
    for cause, counter in (("deadline", "dropped_deadline"), ("no_resource",
                                                               "dropped_no_resource"),
                           ("cr_limit", "cr_drops")):
        # each counted drop of a traced packet is one message with that cause (a packet
        # whose extra segments found no resource counts once too)
        assert (per_msg == cause).sum() <= mac.get(counter, 0)


def test_categories_are_fixed_so_runs_concatenate():
    from sgcp_des.protocol.messages import MSG_TYPES
    from sgcp_des.radio.types import CAUSES
    from sgcp_des.trace import CATEGORIES

    assert tuple(CATEGORIES["msg_type"]) == tuple(MSG_TYPES)
    assert tuple(CATEGORIES["cause"]) == tuple(CAUSES)
    a = sd.run(sd.tiny_scene(POSITIONS, method="beacons", duration_s=0.3))
    b = sd.run(sd.tiny_scene(POSITIONS, method="sgcp", duration_s=0.3))
    for name in ("messages", "receptions", "transmissions", "clusters", "detections"):
        if name not in a.tables or name not in b.tables:
            continue
        both = pd.concat([a.tables[name], b.tables[name]], ignore_index=True)
        for col in ("msg_type", "cause", "drop_cause", "role", "source"):
            if col in both.columns:
                assert isinstance(both[col].dtype, pd.CategoricalDtype), (name, col)
                assert list(both[col].cat.categories) == list(CATEGORIES[col])
