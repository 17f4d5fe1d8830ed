"""The dose-matched placebo: LCEW's warning episodes of each vehicle, at random places of its
LC window (counted in the vehicle's own ego-steps)."""

from __future__ import annotations

import numpy as np
import pandas as pd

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


def test_the_placebo_gives_each_vehicle_its_episodes_inside_its_window_at_drawn_places():
    episodes = pd.DataFrame(
        {
            "vehicle": ["a", "a", "b"],
            "start": [5.0, 7.0, 30.0],
            "end": [5.2, 7.4, 30.0],
            "steps": [3, 5, 1],
            "location": ["rear", "front", "front"],
            "window_steps": [40, 40, 10],
        }
    )
    placebo = DosePlacebo(episodes, seed=4)
    warned = _drive(placebo, {"a": 40, "b": 10, "c": 30})
    assert warned["c"] == []  # the source never warned c
    assert len(warned["a"]) == 8 and len(warned["b"]) == 1  # the dose: 3 + 5 ego-steps, 1
    plan = placebo.plan("a")
    assert sorted((n, loc) for _, n, loc in plan) == [(3, "rear"), (5, "front")]
    (u0, n0, _), (u1, n1, _) = sorted(plan)
    assert 0 <= u0 and u0 + n0 <= u1 and u1 + n1 <= 40  # inside the window, never overlapping
    assert [k for k, _ in warned["a"]] == sorted(list(range(u0, u0 + n0)) + list(range(u1, u1 + n1)))
    # a shorter LC window in the placebo's run cuts the dose: what lies beyond is not given
    short = _drive(DosePlacebo(episodes, seed=4), {"a": u1, "b": 10})
    assert len(short["a"]) == n0
    # drawn from (seed, vehicle): the same plan again; other seeds other places
    assert DosePlacebo(episodes, seed=4).plan("a") == plan
    assert len({tuple(DosePlacebo(episodes, seed=s).plan("a")) for s in range(10)}) > 3
