"""The drivers' perception–reaction time in real SUMO runs (issue 25, item 7): in a queue a
leader brakes, and its follower starts braking a reaction time later — 1.7 s unwarned, 1.3 s
warned, 0.4 s apart — where SUMO's own W99 driver starts within about 0.5 s (its perception
thresholds; at 15 m/s and a 27 m gap they alone hold W99 back 1.6 s, docs/decisions.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import straight_road
from lcew.pipeline.defaults import default
from lcew.simulation.config import ScenarioConfig, SimConfig
from lcew.simulation.runner import SumoRun
from lcew.simulation.scenario import ScenarioFiles

BRAKE_AT_S = 40.0


def _braking_onsets(tmp_path, response: str, warned: bool) -> tuple[float, float, dict]:
    """(leader's, follower's) first step below -0.5 m/s^2 after the leader, in a 5 m/s queue,
    is told to brake 2.5 m/s^2, and the run's reaction counts."""
    scenario = default(ScenarioConfig)
    scenario = dataclasses.replace(scenario, drivers=dataclasses.replace(scenario.drivers, response=response))
    d = scenario.drivers
    routes = tmp_path / f"{response}{warned}.rou.xml"
    car = (
        f'carFollowModel="W99" laneChangeModel="SL2015" cc1="{d.headway_unwarned}" minGap="{d.min_gap}" '
        f'accel="{d.accel}" decel="{d.decel}" emergencyDecel="{d.emergency_decel}" speedFactor="1"'
    )
    routes.write_text(  # steady car following at 5 m/s by t = 40 s
        f'<routes><vType id="lead" maxSpeed="5" {car}/><vType id="follow" maxSpeed="6" {car}/>'
        '<route id="r" edges="ab"/>'
        '<vehicle id="leader" type="lead" route="r" depart="0" departPos="75" departSpeed="5"/>'
        '<vehicle id="follower" type="follow" route="r" depart="0" departPos="60" departSpeed="5"/>'
        "</routes>"
    )
    files = ScenarioFiles(net=straight_road(tmp_path), routes=routes, directory=tmp_path)
    leader_acc, follower_acc = [], []
    with SumoRun(files, scenario, default(SimConfig)) as run:
        for _ in range(int((BRAKE_AT_S + 8) / 0.1)):
            st = run.step()
            t = st.time
            if warned and t == pytest.approx(1.0):
                run.delays.warned.add("follower")
            if t == pytest.approx(BRAKE_AT_S):
                run.traci.vehicle.slowDown("leader", 5.0 / 3, 4.0 / 3)  # 2.5 m/s^2
            if t >= BRAKE_AT_S - 2:
                acc = dict(zip(st.ids, st.accel))
                leader_acc.append((t, acc["leader"]))
                follower_acc.append((t, acc["follower"]))
        counts = dict(run.delays.counts) if run.delays is not None else {}
    leader_on = next(t for t, a in leader_acc if a < -0.5)
    follower_on = next(t for t, a in follower_acc if t >= leader_on - 1.0 and a < -0.5)
    return leader_on, follower_on, counts


def test_a_follower_brakes_a_reaction_time_after_its_leader_and_a_warned_one_04_s_sooner(tmp_path):
    lead, unwarned, counts = _braking_onsets(tmp_path, "delay", warned=False)
    lead_w, warned, _ = _braking_onsets(tmp_path, "delay", warned=True)
    lead_sumo, sumo_own, _ = _braking_onsets(tmp_path, "headway", warned=False)
    assert counts["brake"] == 1  # the one stimulus: the leader's braking
    d = default(ScenarioConfig).drivers
    assert unwarned - lead == pytest.approx(d.reaction_time_unwarned, abs=0.15)
    assert warned - lead_w == pytest.approx(d.reaction_time_warned, abs=0.15)
    assert (unwarned - lead) - (warned - lead_w) == pytest.approx(0.4, abs=0.11)
    assert sumo_own - lead_sumo <= 0.6  # SUMO's own driver in a queue: hardly a reaction time


def test_stimuli_are_a_leader_starting_to_brake_or_a_closer_vehicle_cutting_in():
    """The stimulus rules on hand-made states: braking onsets count once, a mild brake and a
    leader already braking do not; a new closer leader in the follower's own lane is a
    cut-in, a new leader after the follower's own lane change or farther away is not."""
    from lcew.simulation.reaction_time import ReactionDelays

    delays = ReactionDelays(
        unwarned_s=1.7,
        warned_s=1.3,
        stimulus_decel=0.5,
        look_ahead_m=100.0,
        release_ttc_s=1.0,
        release_gap_m=1.5,
    )
    ids = ["a", "b", "c", "d"]
    lanes = np.array([0, 0, 1, 1])
    leaders = [("b", 10.0), ("", np.inf), ("d", 30.0), ("", np.inf)]
    assert delays.stimuli(ids, np.array([0.0, 0.0, 0.0, 0.0]), leaders, lanes) == []
    assert delays.stimuli(ids, np.array([0.0, -0.3, 0.0, -2.0]), leaders, lanes) == [("c", "brake")]
    assert delays.stimuli(ids, np.array([0.0, -2.0, 0.0, -3.0]), leaders, lanes) == [("a", "brake")]
    cut_in = [("x", 6.0), ("", np.inf), ("y", 50.0), ("", np.inf)]  # a: closer; c: farther
    assert delays.stimuli(ids, np.zeros(4), cut_in, lanes) == [("a", "cut_in")]
    own_change = [("x", 6.0), ("", np.inf), ("z", 5.0), ("", np.inf)]
    assert delays.stimuli(ids, np.zeros(4), own_change, np.array([0, 0, 0, 1])) == []  # c changed lane
