"""The dose-matched placebo of Table 3: LCEW's warnings with what they said taken out.

From LCEW's cell of the same penetration and seed it takes, per vehicle, the warning episodes
(their number, lengths in ego-steps and front / rear locations) and the length of the vehicle's
LC window (how many steps it was an ego); in its own run it places those episodes, in random
order and with random gaps (never overlapping), within the same vehicle's LC window, counted in
that vehicle's own ego-steps (an LC process can pause: its steps are what the warner sees).
Vehicles LCEW never warned are never warned. So the placebo gives each driver LCEW's dose — as many
reactions, as long under the warned reaction time — at times unrelated to any conflict:
LCEW − placebo is what the warning says, placebo − none what reacting does.
"""

from __future__ import annotations

import zlib

import numpy as np
import pandas as pd

from lcew.risk.warnings import WarningDecision
from lcew.simulation.metrics import warning_episodes

#: the columns of a cell's warnings.parquet (one row per warning episode)
EPISODE_COLUMNS = ["vehicle", "start", "end", "steps", "location", "window_steps"]


class DosePlacebo:
    """A warner for :func:`lcew.simulation.closed_loop.run_closed_loop` (``step(states,
    egos)``), bound to the loop's vehicle names by :meth:`bind`."""

    history_frames = 0

    def __init__(self, episodes: pd.DataFrame, *, seed: int):
        self.seed = seed
        self._episodes = {vid: g for vid, g in episodes.groupby("vehicle")}
        self._seen: dict[str, int] = {}  # ego-steps of each vehicle so far
        self._plan: dict[str, list[tuple[int, int, str]]] = {}
        self._names: dict[int, str] = {}

    def bind(self, names: dict[int, str]) -> None:
        self._names = names

    def plan(self, vid: str) -> list[tuple[int, int, str]]:
        """(first ego-step, ego-steps, location) of each episode, drawn from (seed, vehicle id):
        the source's episodes in random order with random gaps inside its LC window."""
        g = self._episodes.get(vid)
        if g is None:
            return []
        rng = np.random.default_rng([self.seed, zlib.crc32(vid.encode()), 0x91AC])
        lengths = g["steps"].to_numpy(dtype=int)
        free = max(int(g["window_steps"].iloc[0]) - int(lengths.sum()), 0)
        # k episodes and k + 1 gaps that share the free steps: sorted uniform cut points
        cuts = np.sort(rng.integers(0, free + 1, len(lengths)))
        gaps = np.diff(np.concatenate([[0], cuts]))
        order = rng.permutation(len(lengths))
        out, at = [], 0
        for gap, k in zip(gaps, order):
            at += int(gap)
            out.append((at, int(lengths[k]), str(g["location"].iloc[k])))
            at += int(lengths[k])
        return out

    def step(self, states, egos) -> dict[int, WarningDecision]:
        out = {}
        for ego in egos:
            vid = self._names[ego]
            if vid not in self._seen:
                self._seen[vid], self._plan[vid] = 0, self.plan(vid)
            k = self._seen[vid]
            self._seen[vid] = k + 1
            location = next((loc for u, n, loc in self._plan[vid] if u <= k < u + n), None)
            out[ego] = WarningDecision(ego, location is not None, location, source="placebo")
        return out


def episode_table(warned: pd.DataFrame, ego_steps: pd.DataFrame, step_s: float) -> pd.DataFrame:
    """A cell's warning episodes (``warned``: time, vehicle, location of each warned ego-step)
    with each vehicle's LC window (``ego_steps``: time, vehicle of each ego-step)."""
    episodes = warning_episodes(warned[["time", "vehicle"]], step_s)
    if episodes.empty:
        return pd.DataFrame(columns=EPISODE_COLUMNS)
    loc = warned.set_index(["vehicle", "time"])["location"]
    episodes["location"] = [loc.get((v, s), "front") for v, s in zip(episodes["vehicle"], episodes["start"])]
    episodes["steps"] = np.round((episodes["end"] - episodes["start"]) / step_s).astype(int) + 1
    window = ego_steps.groupby("vehicle").size().rename("window_steps")
    return episodes.join(window, on="vehicle")[EPISODE_COLUMNS].reset_index(drop=True)
