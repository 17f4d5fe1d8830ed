"""The dose-matched placebo: LCEW's warning sequence of each vehicle at a random start in its
LC window (counted in the vehicle's own ego-steps), what a shorter window leaves out carried
over to another ego, and the per-cell dose table."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lcew.simulation.comparison import dose_table
from lcew.simulation.placebo import EPISODE_COLUMNS, DosePlacebo, episode_table

STEP = 0.1


def test_a_cells_episodes_carry_their_length_location_and_the_vehicles_lc_window():
    warned = pd.DataFrame(
        {
            "time": [5.0, 5.1, 5.2, 7.0],
            "vehicle": ["a", "a", "a", "a"],
            "location": ["rear", "rear", "front", "front"],
        }
    )
    egos = pd.DataFrame({"time": np.round(np.arange(4.0, 8.05, STEP), 1), "vehicle": "a"})
    t = episode_table(warned, egos, STEP)
    assert list(t.columns) == EPISODE_COLUMNS
    assert t[["start", "steps", "location"]].values.tolist() == [[5.0, 3, "rear"], [7.0, 1, "front"]]
    assert (t["window_steps"] == 41).all()


def _drive(placebo, ego_steps: dict[str, int]):
    """Each vehicle an ego for its number of steps (interleaved): its warned step indices."""
    names = {k + 1: v for k, v in enumerate(ego_steps)}
    placebo.bind(names)
    warned = {v: [] for v in ego_steps}
    for k in range(max(ego_steps.values())):
        egos = [e for e, v in names.items() if k < ego_steps[v]]
        for ego, d in placebo.step(None, egos).items():
            if d.warn:
                warned[names[ego]].append((k, d.location))
    return warned


EPISODES = pd.DataFrame(
    {
        "vehicle": ["a", "a", "b"],
        "start": [5.0, 7.0, 30.0],
        "end": [5.2, 7.4, 30.0],
        "steps": [3, 5, 1],
        "location": ["rear", "front", "front"],
        "window_steps": [40, 40, 10],
    }
)


def test_the_placebo_gives_each_vehicle_its_warning_sequence_shifted_to_a_drawn_start_in_its_window():
    placebo = DosePlacebo(EPISODES, seed=4, step_s=STEP)
    warned = _drive(placebo, {"a": 40, "b": 10, "c": 30})
    assert warned["c"] == []  # the source never warned c, and nothing was carried over
    assert placebo.carried == 0 and placebo.undelivered == 0
    plan = placebo.plan("a")
    # LCEW's sequence as it was: 3 rear steps, then 5 front ones 2.0 s (20 steps) after its start
    (u0, n0, loc0), (u1, n1, loc1) = plan
    assert (n0, loc0, n1, loc1, u1 - u0) == (3, "rear", 5, "front", 20)
    assert 0 <= u0 and u1 + n1 <= 40  # inside the window
    assert [k for k, _ in warned["a"]] == list(range(u0, u0 + 3)) + list(range(u1, u1 + 5))
    assert [loc for _, loc in warned["a"]] == ["rear"] * 3 + ["front"] * 5
    assert len(warned["b"]) == 1
    # drawn from (seed, vehicle): the same plan again; other seeds other starts
    assert DosePlacebo(EPISODES, seed=4, step_s=STEP).plan("a") == plan
    assert len({DosePlacebo(EPISODES, seed=s, step_s=STEP).plan("a")[0][0] for s in range(10)}) > 3


def test_a_sequence_longer_than_the_window_is_squeezed_into_it():
    paused = EPISODES.assign(window_steps=[12, 12, 10])  # the source's LC process paused
    (u0, n0, _), (u1, n1, _) = DosePlacebo(paused, seed=1, step_s=STEP).plan("a")
    assert u0 >= 0 and u0 + n0 <= u1 and u1 + n1 <= 12


def test_episodes_a_shorter_window_leaves_out_are_carried_over_to_an_ego_with_nothing_pending():
    """The placebo's run ends a's LC window before its second episode: once a has not been an
    ego for pause_steps, that episode goes to an ego with nothing pending (c) -- the cell's dose
    is kept."""
    (u0, n0, _), (u1, n1, _) = DosePlacebo(EPISODES, seed=4, step_s=STEP).plan("a")
    placebo = DosePlacebo(EPISODES, seed=4, step_s=STEP)
    warned = _drive(placebo, {"a": u1, "c": 60})
    assert [k for k, _ in warned["a"]] == list(range(u0, u0 + n0))
    at = u1 + placebo.pause_steps - 1  # c's ego-step when a's absence reached pause_steps
    assert warned["c"] == [(k, "front") for k in range(at, at + n1)]
    # b never became an ego and LCEW's warning of it (30.0 s) is not late_s old: undelivered
    assert placebo.carried == 1 and placebo.undelivered == 1
    # with no step left to give it, it stays undelivered (and says so)
    alone = DosePlacebo(EPISODES, seed=4, step_s=STEP)
    _drive(alone, {"a": u1})
    assert alone.carried == 0
    assert alone.undelivered == 2  # a's second episode, b's one


def test_a_carried_over_rest_never_touches_the_receivers_last_episode():
    """Touching episodes would merge into one (the dose would shrink): an ego warned in the
    step before is no receiver. a's rest is banked at step 29; c was warned up to step 28."""
    c = {"vehicle": "c", "start": 1.0, "end": 3.8, "steps": 29, "location": "rear", "window_steps": 29}
    # no room to shift: both sequences start at 0
    episodes = pd.concat([EPISODES.iloc[:2].assign(window_steps=25), pd.DataFrame([c])], ignore_index=True)
    for seed in range(8):
        placebo = DosePlacebo(episodes, seed=seed, step_s=STEP)
        warned = _drive(placebo, {"a": 20, "c": 60, "d": 60})
        assert [k for k, _ in warned["c"]] == list(range(29))
        assert warned["d"] == [(k, "front") for k in range(29, 34)], seed


def test_the_dose_table_pairs_placebo_and_lcew_cells_and_flags_those_outside_ten_percent():
    cell = lambda w, seed, ep, rx, sec: {  # noqa: E731
        "warning": w,
        "penetration": 0.15,
        "seed": seed,
        "warning_episodes": ep,
        "reactions": rx,
        "short_type_vehicle_s": sec,
        **({"placebo_carried_episodes": 7, "placebo_undelivered_episodes": 1} if w == "placebo" else {}),
    }
    cells = pd.DataFrame(
        [
            cell("lcew", 1, 100, 120, 300.0),
            cell("placebo", 1, 80, 126, 285.0),  # reactions, seconds within 10 %: 1.05, 0.95
            cell("lcew", 2, 100, 120, 300.0),
            cell("placebo", 2, 100, 120, 400.0),  # the warned seconds 1.33x
            cell("none", 1, 0, 0, 0.0),
            cell("lcew", 3, 50, 60, 100.0),  # no placebo cell of seed 3: no row
        ]
    )
    t = dose_table(cells).set_index("seed")
    assert list(t.index) == [1, 2]
    assert t.loc[1, "reactions_ratio"] == pytest.approx(1.05) and t.loc[1, "matched"]
    assert t.loc[2, "short_type_vehicle_s_ratio"] == pytest.approx(4 / 3) and not t.loc[2, "matched"]
    assert t.loc[1, "placebo_carried_episodes"] == 7


def test_the_sequence_of_a_vehicle_that_never_becomes_an_ego_goes_to_another_ego_late_s_after_lcews_warning():
    """Neither a (LCEW first warned it at 5.0 s) nor b (30.0 s) becomes an ego in the placebo's
    run (a ramp queue can hold a vehicle back): each counts as undelivered until late_s after
    LCEW's first warning of it, then its whole sequence goes to an ego with nothing pending."""
    placebo = DosePlacebo(EPISODES, seed=4, step_s=STEP, late_s=2.0)
    placebo.bind({1: "c"}, start_s=28.0)  # the first step's time: a is due, b after 32.0 s
    c_warned, before = [], None
    for k in range(100):
        if k == 30:  # 31.0 s
            before = placebo.undelivered
        if placebo.step(None, [1])[1].warn:
            c_warned.append(round(28.0 + k * STEP, 1))
    assert before == 1  # b's one episode; a's have begun
    # a's sequence as LCEW gave it (3 steps, 5 steps 2.0 s later) from c's first step; b's at 32.1 s
    assert c_warned == [28.0, 28.1, 28.2, 30.0, 30.1, 30.2, 30.3, 30.4, 32.1]
    assert placebo.carried == 3 and placebo.undelivered == 0
    # b turning up later gets nothing of its own: its sequence was given
    placebo.bind({1: "c", 2: "b"}, start_s=28.0)
    assert not placebo.step(None, [2])[2].warn


def test_a_vehicle_that_becomes_an_ego_in_time_keeps_its_own_sequence():
    placebo = DosePlacebo(EPISODES[EPISODES["vehicle"] == "b"], seed=4, step_s=STEP, late_s=2.0)
    placebo.bind({1: "b", 2: "c"}, start_s=31.0)  # b an ego from 31.0 s, before it is due
    warned = {1: [], 2: []}
    for _ in range(30):
        for ego, d in placebo.step(None, [1, 2]).items():
            warned[ego] += [d.location] if d.warn else []
    assert warned == {1: ["front"], 2: []} and placebo.carried == 0 and placebo.undelivered == 0
