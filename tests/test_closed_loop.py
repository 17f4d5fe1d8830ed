"""Short closed-loop SUMO runs: each warner runs, penetration 0 equals no warning, reactions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from lcew.errors import ConfigError
from lcew.models.baselines import constant_velocity
from lcew.pipeline.defaults import default, warner_config
from lcew.risk.warner import Warner
from lcew.risk.warnings import WarningConfig, WarningDecision
from lcew.simulation.closed_loop import BLINKERS, ClosedLoopConfig, origin_kind, run_closed_loop
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.scenario import VTYPE_WARNED

#: every test here runs SUMO or several processes (left out of `make test-fast`)
pytestmark = pytest.mark.integration


# the warning mechanics on the free demand: a share of all vehicles equipped
CL = default(ClosedLoopConfig, measured_min=1.0, penetration_as="equipped_share")


def _run(tmp_path, kind, penetration, seed=21, cl=CL, **kw):
    warner = None
    if kind != "none":
        cfg = warner_config(obs_frames=10, horizon=20, kernel="l2", warning=default(WarningConfig, kind=kind))
        warner = Warner(cfg, predictor=lambda x, a, m: constant_velocity(x, 20) * m[:, None, None, :])
    sim = default(SimConfig, seed=seed, warmup_min=1.0, penetration=penetration)
    return run_closed_loop(
        default(ScenarioConfig), sim, cl, warner, tmp_path / f"{kind}{penetration}", progress=False, **kw
    )


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("cl"), "none", 0.0)


def test_penetration_zero_is_identical_to_no_warning(baseline, tmp_path):
    r = _run(tmp_path, "ttc", 0.0)
    assert r.summary["reactions"] == 0 and len(r.reactions) == 0 and r.summary["ego_steps"] == 0
    assert r.summary["throughput"] == baseline.summary["throughput"] > 0
    pd.testing.assert_frame_equal(r.per_vehicle, baseline.per_vehicle)


@pytest.mark.parametrize("kind", ["ttc", "lcew"])
def test_warners_run_warn_and_react(baseline, tmp_path, kind):
    # two measured minutes: in one, conf/'s scenario gave the TTC warner no warning to react to
    cl = dataclasses.replace(CL, measured_min=2.0)
    r = _run(tmp_path, kind, 0.5, cl=cl)
    s = r.summary
    assert s["reactions"] > 0 and len(r.reactions) == s["reactions"]
    assert s["reactions_speed"] + s["reactions_response_time"] == s["reactions"]
    assert s["reactions_speed"] > 0 and s["reactions_response_time"] > 0
    # warnings are counted per ego-step; reactions are gated to one per second per driver
    assert s["ego_steps"] > s["ego_steps_warned"] >= s["reactions"]
    assert 0 < s["warn_rate_per_ego_step"] < 1
    # the warnings as episodes: at least one per warned ego, at most one per warned ego-step
    assert 0 < s["warned_egos"] <= s["egos"]
    assert s["warned_egos"] <= s["warning_episodes"] <= s["ego_steps_warned"]
    assert s["warning_episodes_per_warned_ego"] == pytest.approx(s["warning_episodes"] / s["warned_egos"])
    warned = r.per_vehicle.loc[r.per_vehicle["reactions"] > 0]
    assert warned["equipped"].all()  # only equipped vehicles are warned
    # egos: the LC kinds of closed_loop.ego_kinds (mainline LCs and ramp merges), both warned
    assert set(r.reactions["vehicle"].map(origin_kind)) == set(CL.ego_kinds) == {"mainline", "ramp"}
    assert 0 < s["equipped_lc_share"] < s["equipped_share"] <= 1
    # in congestion some LC vehicle closes on a leader (DRAC > 0) and none is undefined
    assert s["lc_vehicles"] > 0 and (r.per_vehicle["max_drac"] > 0).any()
    assert np.isfinite(r.per_vehicle["max_drac"]).all()
    assert len(r.per_minute) == cl.measured_min and (r.per_minute["mean_speed_mps"] > 0).all()


class ForcedWarner:
    """Warns every ego it is asked about, every step (front for even ids, rear for odd)."""

    history_frames = 0

    def step(self, states, egos):
        return {e: WarningDecision(e, True, "front" if e % 2 == 0 else "rear", 20, 1) for e in egos}


@pytest.mark.parametrize("scope", ["warning", "lc", "trip"])
def test_a_forced_warning_triggers_the_drawn_reaction_at_the_next_step(tmp_path, scope):
    seen = {}

    def probe(traci, t):  # what SUMO says each vehicle does
        for vid in traci.vehicle.getIDList():
            seen[round(t, 1), vid] = (
                traci.vehicle.getAcceleration(vid),
                traci.vehicle.getSpeed(vid),
                traci.vehicle.getTypeID(vid),
            )

    sim = default(SimConfig, seed=5, warmup_min=1.0, penetration=0.9)
    cl = dataclasses.replace(CL, response_time_scope=scope)
    scenario = default(ScenarioConfig)  # the shortened response time as the warned vType's cc1
    scenario = dataclasses.replace(
        scenario, drivers=dataclasses.replace(scenario.drivers, response="headway")
    )
    r = run_closed_loop(scenario, sim, cl, ForcedWarner(), tmp_path / "forced", progress=False, probe=probe)
    reactions = r.reactions
    assert len(reactions) > 20 and set(reactions["kind"]) == {"speed", "response_time"}
    assert set(reactions["location"]) == {"front", "rear"}
    # one reaction per reaction_duration_s at most, while the warning goes on every step
    assert reactions.groupby("vehicle")["time"].diff().dropna().min() > CL.reaction_duration_s
    checked = {"brake": 0, "brake_as_drawn": 0, "accel": 0, "type": 0}
    for rx in reactions.itertuples():
        before, after = seen[round(rx.time, 1), rx.vehicle], seen.get((round(rx.time + 0.1, 1), rx.vehicle))
        if after is None:
            continue  # left the network
        if rx.kind == "response_time":
            assert after[2] == VTYPE_WARNED
            checked["type"] += 1
        elif rx.location == "front":
            assert rx.accel == rx.accel_drawn < 0  # decelerate for a front warning
            # at least that hard (W99 may brake harder), unless that would stop the car within
            # the reaction: SUMO then spreads the braking to standstill over the duration
            floor = max(rx.accel, -before[1] / CL.reaction_duration_s)
            assert after[0] <= floor + 1e-6
            checked["brake"] += 1
            checked["brake_as_drawn"] += after[0] == pytest.approx(rx.accel, abs=1e-6)
        else:
            assert 0 <= rx.accel <= rx.accel_drawn  # accelerate for a rear warning, into room
            if rx.accel > 0:
                assert after[0] == pytest.approx(rx.accel, abs=1e-6)
                checked["accel"] += 1
    # every branch seen several times; some brakings exactly as drawn (the others harder: W99's own)
    assert min(checked["brake"], checked["accel"], checked["type"]) > 3 and checked["brake_as_drawn"] > 0, (
        checked
    )
    # the shortened response time: scope lc reverts the vType when the LC process is over
    # (the ego is asked about no more), scope warning 1 s after its last warned step (here: the
    # ego is warned at every step it is asked about), scope trip keeps it
    first_short = reactions[reactions["kind"] == "response_time"].groupby("vehicle")["time"].min()
    reverted = {
        vid
        for (t, vid), state in seen.items()
        if vid in first_short.index and state[2] == "car" and t > first_short[vid] + 0.15
    }
    shortened = set(first_short.index)
    assert r.summary["short_type_vehicle_s"] > 0
    if scope != "trip":
        assert len(reverted) >= len(shortened) // 2 > 0
    else:
        assert not reverted


class OnceWarner:
    """Warns each ego once, at its first step as an ego (rear: an acceleration or the shorter
    response time)."""

    history_frames = 0

    def __init__(self):
        self.seen = set()

    def step(self, states, egos):
        out = {e: WarningDecision(e, e not in self.seen, "rear", 20, 1) for e in egos}
        self.seen.update(egos)
        return out


def test_the_shortened_response_time_ends_with_the_warning_under_scope_warning_and_with_the_lc_under_scope_lc(
    tmp_path,
):
    """One warning per ego: scope warning gives the warned vType back reaction_duration_s after
    it (at most two steps later), scope lc keeps it while the ego's LC process goes on."""
    sim = default(SimConfig, seed=5, warmup_min=1.0, penetration=0.9)
    scenario = default(ScenarioConfig)
    scenario = dataclasses.replace(
        scenario, drivers=dataclasses.replace(scenario.drivers, response="headway")
    )
    still_warned = {}
    for scope in ("warning", "lc"):
        types = {}

        def probe(traci, t, types=types):
            for vid in traci.vehicle.getIDList():
                types[round(t, 1), vid] = traci.vehicle.getTypeID(vid)

        cl = dataclasses.replace(CL, response_time_scope=scope)
        r = run_closed_loop(scenario, sim, cl, OnceWarner(), tmp_path / scope, progress=False, probe=probe)
        short = r.reactions[r.reactions["kind"] == "response_time"]
        assert len(short) > 5
        later = [
            types.get((round(t + cl.reaction_duration_s + 0.2, 1), v))
            for t, v in zip(short["time"], short["vehicle"])
        ]
        later = [x for x in later if x is not None]  # still in the network
        still_warned[scope] = sum(x == VTYPE_WARNED for x in later) / len(later)
        assert r.summary["short_type_vehicle_s"] > 0
    assert still_warned["warning"] == 0.0
    assert still_warned["lc"] > 0.5, still_warned  # LC windows last ~30 s from the blinker on


# the lateral variant (the old design's timing, never ahead) is the slow set's: 40 s of SUMO
@pytest.mark.parametrize("ego_from", ["intent", pytest.param("lateral", marks=pytest.mark.slow)])
def test_an_intent_timed_warning_reaches_the_ego_before_its_lateral_motion(tmp_path, ego_from):
    """Egos from SUMO's blinker on: the first warning of most LC egos comes before they move
    sideways (median lead above 1 s); from lateral motion, never before. A warned ego's later
    reaction delays take the warned reaction time."""
    lateral, blinked = {}, set()  # first lateral motion on the segment; blinker on before it

    def probe(traci, t):
        for vid in traci.vehicle.getIDList():
            if (
                vid in lateral
                or not 0 <= traci.vehicle.getPosition(vid)[0] <= default(ScenarioConfig).segment_length
            ):
                continue
            if abs(traci.vehicle.getLateralSpeed(vid)) > CL.lc_v_lat_threshold:
                lateral[vid] = round(t, 1)
            elif traci.vehicle.getSignals(vid) & BLINKERS:  # a blinker on before the motion, not with it
                blinked.add(vid)

    sim = default(SimConfig, seed=5, warmup_min=1.0, penetration=0.9)
    cl = dataclasses.replace(CL, ego_from=ego_from, measured_min=2.0)
    r = run_closed_loop(
        default(ScenarioConfig), sim, cl, ForcedWarner(), tmp_path / ego_from, progress=False, probe=probe
    )
    first_warning = r.reactions.groupby("vehicle")["time"].min()
    # the egos whose intent SUMO showed (a blinker before the first lateral motion)
    moved = first_warning[first_warning.index.isin([v for v in lateral if v in blinked])]
    lead = pd.Series({v: lateral[v] - t for v, t in moved.items()})
    assert len(lead) >= 8
    if ego_from == "intent":
        assert (lead > 0).mean() > 0.6 and lead.median() > 1.0, lead.describe()
    else:
        assert (lead <= 0.1 + 1e-9).all(), lead[lead > 0.1]
    s = r.summary
    assert s["reaction_delays_brake"] > 0 and s["reaction_delays_cut_in"] > 0
    # the merge queue has looming collisions that end a delay early (18 and 38 at seed 5)
    assert 0 < s["reaction_delays_released"] < s["reaction_delays_brake"] + s["reaction_delays_cut_in"]
    assert 0 < s["reaction_delays_warned"] < s["reaction_delays_brake"] + s["reaction_delays_cut_in"]


def test_a_warned_ego_at_its_intent_defers_the_lane_change(tmp_path):
    """Every ego warned at each step: with the deferral (lcAssertive x 0.2 while warned) the egos
    warned at their intent change lanes later than the same vehicles do without it (same seed,
    same demand); the deferrals are counted."""
    crossings = {}

    def run(factor):
        lanes, changes = {}, {}

        def probe(traci, t):
            for vid in traci.vehicle.getIDList():
                lane = traci.vehicle.getLaneIndex(vid)
                edge = traci.vehicle.getRoadID(vid)
                if vid in lanes and lanes[vid] != (edge, lane) and lanes[vid][0] == edge:
                    changes.setdefault(vid, []).append(round(t, 1))  # a lane change within an edge
                lanes[vid] = (edge, lane)

        sim = default(SimConfig, seed=5, warmup_min=1.0, penetration=0.9)
        cl = dataclasses.replace(CL, defer_assertive_factor=factor, measured_min=5.0)
        r = run_closed_loop(
            default(ScenarioConfig),
            sim,
            cl,
            ForcedWarner(),
            tmp_path / f"d{factor}",
            progress=False,
            probe=probe,
        )
        crossings[factor] = changes
        return r

    deferring, plain = run(0.2), run(1.0)
    assert deferring.summary["deferrals"] > 10 and plain.summary["deferrals"] == 0
    rx = deferring.reactions
    warned_at = rx[rx["deferred"]].groupby("vehicle")["time"].min()  # its first deferral

    def first_change_after(factor, vid):
        return next((t for t in crossings[factor].get(vid, []) if t > warned_at[vid]), None)

    later = {}
    for vid in warned_at.index:
        a, b = first_change_after(0.2, vid), first_change_after(1.0, vid)
        if a is not None and b is not None:
            later[vid] = a - b
    later = pd.Series(later)
    assert len(later) > 10
    print(later.sort_values().round(1).to_list())
    assert later.median() > 0 and (later > 0).mean() > 0.5, later.describe()


def test_an_acceleration_is_capped_by_the_room_ahead():
    from lcew.simulation.reactions import leader_capped_accel

    # 20 m gap, both at 5 m/s, 1 s at a, headway 1.3 s: a <= (20 - 6.5) / 1.8 = 7.5
    assert leader_capped_accel(1.0, 5.0, 5.0, 20.0, 1.0, 1.3) == 1.0
    assert leader_capped_accel(1.0, 5.0, 5.0, 8.0, 1.0, 1.3) == pytest.approx(1.5 / 1.8)
    assert leader_capped_accel(1.0, 5.0, 3.0, 4.0, 1.0, 1.3) == 0.0  # closing, no room


def test_ssm_device_is_passive_and_agrees_with_our_drac(baseline, tmp_path):
    r = _run(tmp_path, "none", 0.0, cl=dataclasses.replace(CL, ssm_drac_threshold=0.3), ssm_check=True)
    assert r.summary["throughput"] == baseline.summary["throughput"]
    pd.testing.assert_frame_equal(r.per_vehicle, baseline.per_vehicle)
    c = r.ssm_check
    assert c["vehicles"] == len(baseline.per_vehicle)
    assert c["ours_above"] > 0 and c["ssm_above"] > 0
    # flagged-or-not on ~20 vehicles; where both flag a vehicle ours is at least SSM's and of the
    # same order: ours takes any car ahead overlapping by >= 0.5 m, SSM's the leader in the lane,
    # and in the merge queue cars straddle lanes (2.8x at seed 21; 0.67-1.5x when only mainline
    # LCs made the traffic). Rank correlation on < 10 vehicles is too noisy to assert.
    assert c["agreement"] >= 0.7
    assert 0.9 < c["median_ratio_both"] < 5.0


def test_simulate_cell_end_to_end(extracted, mlflow_store, tmp_path, compose):
    """`lcew-simulate warning=ttc`: reaction fits from the data, outputs, MLflow."""
    import json

    import mlflow

    from lcew.pipeline.simulate import run

    folder, _ = extracted
    out = tmp_path / "cell"
    overrides = [
        "warning=ttc",
        "penetration=0.5",
        "seed=3",
        "sim.warmup_min=0.5",
        "closed_loop.measured_min=1.0",
        f"extracted_dir={folder / 'extracted'}",
        f"out_dir={out}",
        f"tracking.store_dir={mlflow_store}",
        "tracking.experiment_prefix=test-sim",
        "progress=false",
    ]
    import torch

    torch.set_num_threads(2)
    summary = run(compose("simulate", overrides))
    assert torch.get_num_threads() == 1  # a cell is one thread (conf/simulate.yaml threads)
    assert json.loads((out / "summary.json").read_text())["throughput"] == summary["throughput"]
    assert summary["accel_fit"]["mean"] > 0 and summary["decel_fit"]["std"] > 0
    assert len(pd.read_parquet(out / "per_vehicle.parquet")) == summary["lc_vehicles"]
    every = pd.read_parquet(out / "all_vehicles.parquet")
    assert every["lc"].sum() == summary["lc_vehicles"] and len(every) > summary["lc_vehicles"]
    assert ((every["equip_draw"] < 0.5) == every["equipped"]).all()
    ins = pd.read_parquet(out / "insertions.parquet")
    assert set(every["vehicle"]) <= set(ins.loc[ins["inserted_s"].notna(), "vehicle"])
    assert ins["vehicle"].is_unique and (ins["inserted_s"].dropna() >= ins["depart_s"].dropna().min()).all()
    runs = mlflow.search_runs(experiment_names=["test-sim/simulate"], output_format="list")
    assert [r.data.tags["warning"] for r in runs] == ["ttc"]
    # a finished cell of the same config, code and inputs is not run again (an interrupted
    # grid resumes); any config change runs it
    again = run(compose("simulate", overrides))
    assert again == summary
    assert len(mlflow.search_runs(experiment_names=["test-sim/simulate"], output_format="list")) == 1
    changed = run(compose("simulate", overrides + ["closed_loop.reaction_duration_s=1.5"]))
    assert changed["throughput"] > 0
    assert len(mlflow.search_runs(experiment_names=["test-sim/simulate"], output_format="list")) == 2


def test_placebo_cell_warns_at_the_measured_lcew_rate(extracted, mlflow_store, tmp_path, compose):
    """`lcew-simulate warning=placebo placebo_match=rate` reads LCEW's rate from its cell's summary."""
    import json

    from lcew.pipeline.simulate import run

    folder, _ = extracted
    lcew = tmp_path / "lcew.json"
    lcew.write_text(json.dumps({"warn_rate_per_ego_step": 0.2, "warn_front_share": 0.7}))
    summary = run(
        compose(
            "simulate",
            [
                "warning=placebo",
                "penetration=0.9",
                "seed=3",
                "sim.warmup_min=0.5",
                "closed_loop.measured_min=1.0",
                f"extracted_dir={folder / 'extracted'}",
                f"placebo_rate_from={lcew}",
                "placebo_match=rate",
                f"out_dir={tmp_path / 'cell'}",
                f"tracking.store_dir={mlflow_store}",
                "tracking.experiment_prefix=test-placebo",
                "progress=false",
            ],
        )
    )
    assert summary["placebo_rate"] == 0.2 and summary["ego_steps"] > 50
    sd = (0.2 * 0.8 / summary["ego_steps"]) ** 0.5
    assert abs(summary["warn_rate_per_ego_step"] - 0.2) < 4 * sd
    assert summary["reactions"] > 0


def test_a_dose_matched_placebo_cell_takes_its_episodes_from_the_source_cell(
    extracted, mlflow_store, tmp_path, compose
):
    """`lcew-simulate warning=placebo` (placebo_match=episodes) after a warned cell of the same
    penetration and seed (a TTC cell stands in for LCEW's): it warns only vehicles the source
    warned, with as many episodes, and reports its dose against the source's."""
    from lcew.pipeline.simulate import run

    folder, _ = extracted
    common = [
        "penetration=0.25",
        "seed=3",
        "sim.warmup_min=1.0",
        "closed_loop.measured_min=2.0",
        f"extracted_dir={folder / 'extracted'}",
        f"tracking.store_dir={mlflow_store}",
        "tracking.experiment_prefix=test-dose",
        "progress=false",
    ]
    source = run(compose("simulate", common + ["warning=ttc", f"out_dir={tmp_path / 'src'}"]))
    placebo = run(
        compose(
            "simulate",
            common
            + [
                "warning=placebo",
                f"placebo_rate_from={tmp_path / 'src' / 'summary.json'}",
                f"out_dir={tmp_path / 'pl'}",
            ],
        )
    )
    src_ep = pd.read_parquet(tmp_path / "src" / "warnings.parquet")
    pl_ep = pd.read_parquet(tmp_path / "pl" / "warnings.parquet")
    assert len(src_ep) > 10 and placebo["placebo_match"] == "episodes" and placebo["reactions"] > 0
    # vehicles the source never warned get only episodes carried over from shorter windows
    extra = set(pl_ep["vehicle"]) - set(src_ep["vehicle"])
    assert len(extra) <= placebo["placebo_carried_episodes"]
    dose = {
        k: placebo[f"dose_ratio_{k}"]
        for k in ("warning_episodes", "ego_steps_warned", "reactions", "short_type_vehicle_s")
    }
    print(dose, placebo["placebo_carried_episodes"], placebo["placebo_undelivered_episodes"])
    # measured at seed 3 (episodes / warned ego-steps / reactions / warned seconds): 1.15 / 1.01 /
    # 0.99 / 1.01 (more episodes: an ego whose LC process pauses mid-episode splits it in two);
    # without the carry-over 0.92 / 0.88 / 0.84, without the no-merge rule 1.01 / 0.97 / 0.92 / 0.96
    assert abs(dose["ego_steps_warned"] - 1) <= 0.05 and abs(dose["reactions"] - 1) <= 0.05, dose
    assert abs(dose["short_type_vehicle_s"] - 1) <= 0.1 and 0.95 <= dose["warning_episodes"] <= 1.25, dose
    assert source["reactions"] > 0
    missing = compose(
        "simulate", common + ["warning=placebo", f"placebo_rate_from={tmp_path / 'no' / 'summary.json'}"]
    )
    with pytest.raises(ConfigError, match="placebo_rate_from.*warnings.parquet does not exist"):
        run(missing)


def test_recording_seed_is_refused(compose):
    from lcew.errors import ConfigError
    from lcew.pipeline.simulate import run

    with pytest.raises(ConfigError, match="recording's seed"):
        run(compose("simulate", ["seed=12345"]))


def _cell_rows():
    rows = []
    for seed, base in ((1, 600), (2, 700), (3, 650)):  # seed-to-seed spread >> the effect
        # no warning runs once per seed at penetration 0 and pairs with every penetration
        rows.append(
            {
                "warning": "none",
                "penetration": 0.0,
                "seed": seed,
                "throughput": base,
                "equipped_lc_share": 0.0,
            }
        )
        for pen, extra in ((0.05, 0), (0.15, 2 * seed)):
            for m, gain in (("placebo", 4), ("ttc", 5), ("lcew", 12 + extra)):
                rows.append(
                    {
                        "warning": m,
                        "penetration": pen,
                        "seed": seed,
                        "throughput": base + gain,
                        "equipped_lc_share": 0.03,
                    }
                )
    return pd.DataFrame(rows)


def test_table3_pairs_seeds():
    from scipy import stats

    from lcew.simulation.comparison import table3

    t = table3(_cell_rows()).set_index("penetration")
    assert list(t.index) == [0.05, 0.15] and (t["seeds"] == 3).all()
    assert t.loc[0.05, "lcew_minus_none"] == pytest.approx(12.0)
    assert t.loc[0.05, "lcew_minus_none_ci95"] == pytest.approx(0.0)
    assert t.loc[0.05, "lcew_minus_ttc"] == pytest.approx(7.0)
    assert t.loc[0.05, "lcew_minus_placebo"] == pytest.approx(8.0)
    assert t.loc[0.05, "placebo_minus_none"] == pytest.approx(4.0)
    assert t.loc[0.05, "throughput_none"] == pytest.approx(650.0)
    # paired differences 14, 16, 18: mean 16, t(0.975, 2) * 2 / sqrt(3)
    assert t.loc[0.15, "lcew_minus_none"] == pytest.approx(16.0)
    assert t.loc[0.15, "lcew_minus_none_ci95"] == pytest.approx(4.302653 * 2 / 3**0.5, rel=1e-5)
    mde = (stats.t.ppf(0.975, 2) + stats.t.ppf(0.8, 2)) * 2 / 3**0.5
    assert t.loc[0.15, "lcew_minus_none_mde"] == pytest.approx(mde)
    assert t.loc[0.15, "equipped_lc_share"] == pytest.approx(0.03)


def test_table3_refuses_unpaired_cells():
    from lcew.errors import DataError
    from lcew.simulation.comparison import check_pairing

    ins = pd.DataFrame(
        {
            "vehicle": ["main.0", "ramp.0"],
            "depart_s": [0.1, 0.4],
            "edge": ["main_in", "ramp"],
            "lane": [0, 1],
            "speed_factor": [1.02, 0.97],
            "inserted_s": [0.1, 0.4],
        }
    )
    ok = check_pairing({("none", 0.0, 1): ins, ("lcew", 0.05, 1): ins.assign(inserted_s=[0.1, 0.9])})
    assert ok["cells_checked"] == 2 and ok["actual_insertion_time_differs_share"] == 0.5
    late = ins.assign(depart_s=[0.1, 0.5])
    with pytest.raises(DataError, match="seed 1: the insertions of lcew p0.05 differ.*ramp.0"):
        check_pairing({("none", 0.0, 1): ins, ("lcew", 0.05, 1): late})


def _vehicles(drac):
    """a: equipped at 5 % and changes lane (primary); b: not equipped at 5 %; c: no LC in the
    no-warning run; d: a ramp merge."""
    return pd.DataFrame(
        {
            "vehicle": ["a", "b", "c", "d"],
            "max_drac": drac,
            "max_drac_as_leader": [0.0, 0.0, 0.0, 0.0],
            "max_decel": 1.0,
            "max_jerk": 1.0,
            "lc": [True, True, False, True],
            "equip_draw": [0.01, 0.9, 0.02, 0.01],
            "origin": ["mainline", "mainline", "mainline", "ramp"],
        }
    )


def test_primary_population_is_fixed_by_the_no_warning_run_and_paired_by_id():
    from lcew.simulation.comparison import primary_population, safety_tables

    vehicles = {}
    for seed in (1, 2):
        vehicles[("none", 0.0, seed)] = _vehicles([3.5, 0.0, 0.0, 0.0])
        # under LCEW vehicle a no longer changes lane (and its DRAC drops): it stays in the
        # population, while b's and d's high DRAC must not count
        vehicles[("lcew", 0.05, seed)] = _vehicles([1.0, 5.0, 5.0, 5.0]).assign(lc=[False, True, True, True])
    assert list(primary_population(vehicles, 1, 0.05)) == ["a"]
    cells = pd.DataFrame(
        [
            {"warning": w, "penetration": p, "seed": s}
            for s in (1, 2)
            for w, p in (("none", 0.0), ("lcew", 0.05))
        ]
    )
    primary, secondary = safety_tables(cells, vehicles)
    row = primary[
        (primary["measure"] == "drac_follower_above_3") & (primary["comparison"] == "lcew - none")
    ].iloc[0]
    assert row["difference"] == -1.0 and row["seeds"] == 2
    med = primary[
        (primary["measure"] == "drac_follower_median") & (primary["comparison"] == "lcew - none")
    ].iloc[0]
    assert med["difference"] == pytest.approx(1.0 - 3.5)  # vehicle a alone
    sec = secondary.set_index("warning")
    assert sec.loc["lcew", "secondary_drac_follower_above_3"] == 1.0  # all LC vehicles of the run
    assert sec.loc["none", "primary_population_mean"] == 1.0
    # nobody equipped (every draw above the penetration): no primary comparison, but the table's
    # columns (a headless CSV stopped the report stage in the README's smoke run)
    nobody = {k: v.assign(equip_draw=0.99) for k, v in vehicles.items()}
    empty, _ = safety_tables(cells, nobody)
    assert empty.empty and {"measure", "comparison", "difference"} <= set(empty.columns)


def test_table3_command_writes_tables_and_figure(tmp_path, mlflow_store, compose):
    import json

    from lcew.pipeline.table3 import run

    ins = pd.DataFrame(
        {
            "vehicle": ["a", "b", "c", "d"],
            "depart_s": [0.1, 0.2, 0.3, 0.4],
            "edge": "main_in",
            "lane": 0,
            "speed_factor": 1.0,
            "inserted_s": 0.5,
        }
    )
    for m, thr, pen in (("none", 600, 0.0), ("placebo", 603, 0.15), ("ttc", 605, 0.15), ("lcew", 612, 0.15)):
        cell = tmp_path / "sims" / m / f"p{pen}" / "seed1"
        cell.mkdir(parents=True)
        (cell / "summary.json").write_text(
            json.dumps(
                {
                    "warning": m,
                    "penetration": pen,
                    "seed": 1,
                    "throughput": thr,
                    "collisions": 0,
                    "teleports": 0,
                    "emergency_brakes": 0,
                    "reactions": 0,
                    "ego_steps": 100,
                    "ego_steps_warned": 7,
                    "equipped_lc_share": 0.02,
                    "measured_min": 2.0,
                    "accel_fit": {"mean": 1.0},
                }
            )
        )
        _vehicles([0.5, 2.6, 0.1, 0.2]).to_parquet(cell / "all_vehicles.parquet")
        ins.to_parquet(cell / "insertions.parquet")
    overrides = [
        f"simulations_dir={tmp_path / 'sims'}",
        f"out_dir={tmp_path / 'out'}",
        f"summary_file={tmp_path / 'm.json'}",
        f"metrics_file={tmp_path / 'headline.json'}",
        f"tracking.store_dir={mlflow_store}",
        "tracking.experiment_prefix=test-t3",
    ]
    flat = run(compose("table3", overrides))
    assert flat["p0.15/lcew_minus_none"] == 12.0 and flat["p0.15/lcew_minus_placebo"] == 9.0
    headline = json.loads((tmp_path / "headline.json").read_text())
    assert headline == {"lcew-none_p15": 12}  # the one comparison in the headline
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "counts.csv",
        "dose.csv",
        "endpoints.csv",
        "fig14_max_drac.png",
        "fig15_decel_jerk.png",
        "meta.json",
        "outliers.csv",
        "per_seed.csv",
        "safety.csv",
        "safety_primary.csv",
        "table3.csv",
        "table3.md",
        "tail.csv",
        "tail_comparison.csv",
    ]
    endpoints = pd.read_csv(tmp_path / "out" / "endpoints.csv")
    primary = endpoints[endpoints["family"] == "primary"]
    assert sorted(primary["outcome"]) == ["max_drac", "throughput"]
    assert set(primary["comparison"]) == {"lcew - none"}
    # the header says the cells' measured period (2 min here), not a fixed "15 min"
    md = (tmp_path / "out" / "table3.md").read_text()
    assert "vehicles leaving the segment in 2 min" in md and "15 min" not in md
    # no reactions in LCEW's cell: no ratio, so not matched (0 of 1 cells)
    assert "## Dose: the placebo against LCEW, per cell" in md and "(0 of 1 cells)" in md
    assert json.loads((tmp_path / "out" / "meta.json").read_text()) == {"measured_period": "2 min"}
    # the command prints the table, as evaluate prints Table 2
    from conftest import run_stage

    done = run_stage("table3", *overrides)
    assert done.returncode == 0, done.stderr[-2000:]
    shown = done.stdout + done.stderr
    assert (
        "Table 3 over 4 cells (vehicles leaving the segment in 2 min)" in shown and "lcew_minus_none" in shown
    )
    counts = pd.read_csv(tmp_path / "out" / "counts.csv").set_index("warning")
    assert counts.loc["lcew", "warn_rate_per_ego_step"] == pytest.approx(0.07)
    metrics = json.loads((tmp_path / "m.json").read_text())
    assert metrics["p0.15/lcew_minus_none"] == 12.0 and "p0.15/lcew_minus_none_ci95" not in metrics
    assert "Pairing checked: 4 cells of 1 seeds" in (tmp_path / "out" / "table3.md").read_text()
    # one seed: the claims of conf/table3.yaml are sized, but not tested (no p, no verdict)
    assert primary["claim"].notna().all() and primary["p_claim_holm"].isna().all()
    assert primary["claim_verdict"].isna().all()  # "" in the CSV
    # a claim on an outcome that is no primary endpoint: refused by field, before any output
    bad = run_stage(
        "table3",
        overrides[0],
        f"out_dir={tmp_path / 'out2'}",
        f"summary_file={tmp_path / 'm2.json'}",
        f"metrics_file={tmp_path / 'headline2.json'}",
        *overrides[4:],
        "+endpoints.claims.max_dracc=-0.5",
    )
    assert bad.returncode == 2 and "endpoints.claims.max_dracc" in bad.stderr
    assert "Traceback" not in bad.stderr
    assert not (tmp_path / "out2").exists() and not (tmp_path / "m2.json").exists()


def test_hydra_multirun_runs_cells_in_parallel_processes(extracted, mlflow_store, tmp_path):
    """`lcew-simulate --multirun hydra/launcher=joblib warning=none,ttc`: one libsumo
    per job process, each cell its own outputs and MLflow run."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    import mlflow

    folder, _ = extracted
    root = Path(__file__).resolve().parents[1]
    cmd = [
        sys.executable,
        "-m",
        "lcew.pipeline.simulate",
        "--multirun",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        "warning=none,ttc",
        "penetration=0.5",
        "seed=4",
        "sim.warmup_min=0.5",
        "closed_loop.measured_min=0.5",
        f"extracted_dir={folder / 'extracted'}",
        f"tracking.store_dir={mlflow_store}",
        "tracking.experiment_prefix=test-multirun",
        f"out_dir={tmp_path}/cells/${{warning.kind}}",
        f"hydra.sweep.dir={tmp_path}/multirun",
        "progress=false",
    ]
    done = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    summaries = {
        w: json.loads((tmp_path / "cells" / w / "summary.json").read_text()) for w in ("none", "ttc")
    }
    assert summaries["none"]["reactions"] == 0 and summaries["ttc"]["reactions"] > 0
    runs = mlflow.search_runs(experiment_names=["test-multirun/simulate"], output_format="list")
    cells = [r for r in runs if "warning" in r.data.tags]
    (sweep,) = [r for r in runs if "warning" not in r.data.tags]  # the multirun's parent run
    assert sorted(r.data.tags["warning"] for r in cells) == ["none", "ttc"]
    assert {r.info.status for r in runs} == {"FINISHED"}
    assert sweep.info.run_name == "sweep-simulate" and "warning=none,ttc" in sweep.data.tags["lcew.sweep"]
    assert {r.data.tags["mlflow.parentRunId"] for r in cells} == {sweep.info.run_id}
    assert {d.dataset.name for r in cells for d in r.inputs.dataset_inputs} == {"extraction"}
