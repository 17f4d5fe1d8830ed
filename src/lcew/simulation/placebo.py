"""The dose-matched placebo of Table 3: LCEW's warnings with what they said taken out.

From LCEW's cell of the same penetration and seed it takes, per vehicle, the warning sequence
(its episodes: lengths in ego-steps, front / rear locations and the gaps between them) and the
length of the vehicle's LC window (how many steps it was an ego). In its own run it shifts that
sequence as a whole to a random start within the same vehicle's LC window, counted in the
vehicle's own ego-steps (an LC process can pause: its steps are what the warner sees). Only the
start is drawn: LCEW's bursts (a warning that flickers on and off) stay bursts, so a placebo
episode draws as many reactions and as long a warned reaction time as LCEW's did.

A vehicle's LC window is not the same in the placebo's run (windows of ~30 s differ by a third
between arms, and the end of a window cannot be known online): once a vehicle has not been an
ego for ``pause_steps`` before its sequence is over, the episodes not yet begun are *carried
over* to an ego drawn at random among those with nothing pending and not warned in the step
before (a rest touching the receiver's last episode would merge into it). So the cell gets
LCEW's dose (measured before this: 93-99 % of the episodes a placebo failed to give were of
vehicles whose window had been shorter) at times unrelated to any conflict, and the per-cell
counts say how much was carried. Vehicles LCEW never warned get only carried-over episodes.

A vehicle LCEW warned may never become an ego in the placebo's run at all: a queue on the ramp
can hold it back until the cell ends (measured at 15 %, seed 1 of 2026-12-24: 20 of LCEW's 76
warned vehicles, 228 episodes, reached no LC window in the placebo's run, and the cell got 0.75
of LCEW's reactions). Once ``late_s`` of simulated time have passed since LCEW's first warning
of such a vehicle, its whole sequence goes to the bank too; if it becomes an ego later it gets
only carried-over episodes. Until then its episodes count as undelivered.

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

#: one planned episode: (first ego-step of the receiving vehicle, ego-steps, location)
Episode = tuple[int, int, str]


class DosePlacebo:
    """A warner for :func:`lcew.simulation.closed_loop.run_closed_loop` (``step(states,
    egos)``), bound to the loop's vehicle names by :meth:`bind`."""

    history_frames = 0

    def __init__(
        self,
        episodes: pd.DataFrame,
        *,
        seed: int,
        step_s: float = 0.1,
        pause_steps: int = 10,
        late_s: float = 30.0,
    ):
        self.seed, self.step_s = seed, step_s
        #: a vehicle not yet an ego this long after LCEW first warned it is taken as absent. The
        #: placebo's first warning of a vehicle came at most 18 / 36 s after LCEW's for 90 / 95 %
        #: of the 820 vehicles both warned (14 cells, 2026-12-24, late_s 60). 30 s and 60 s each
        #: matched 12 of those 14 cells' reactions and seconds within 10 % (before: 7); the
        #: two others fell short by what was still undelivered when the cell ended
        self.late_s = late_s
        #: an ego's LC window is over once it has not been an ego for this many steps (an LC
        #: process can pause: SUMO's blinker goes off and on while the ego waits for a gap)
        self.pause_steps = pause_steps
        self._away: dict[str, int] = {}  # steps since each vehicle with a rest was last an ego
        self._episodes = {vid: g.sort_values("start") for vid, g in episodes.groupby("vehicle")}
        self._seen: dict[str, int] = {}  # ego-steps of each vehicle so far
        self._plan: dict[str, list[Episode]] = {}
        self._names: dict[int, str] = {}
        self._last_egos: set[str] = set()
        self._bank: list[list[Episode]] = []  # carried-over rests, offsets from their first step
        self._frame = 0
        self._start_s = 0.0  # simulated time of the first step (bind)
        # vehicles LCEW warned, by the time after which one never an ego here counts as absent
        first = episodes.groupby("vehicle")["start"].min() + late_s
        self._due = sorted(zip(first.to_numpy(dtype=float).tolist(), first.index.astype(str).tolist()))
        self._absent: set[str] = set()  # vehicles whose whole sequence went to the bank
        #: episodes handed on from a vehicle whose LC window ended before they began (every
        #: hand-over counted: a rest can move several times)
        self.carried = 0

    def bind(self, names: dict[int, str], start_s: float = 0.0) -> None:
        """The loop's vehicle names (integer id -> SUMO id, filled as vehicles appear) and the
        simulated time of the first :meth:`step`."""
        self._names, self._start_s = names, start_s

    @property
    def undelivered(self) -> int:
        """Episodes not begun (yet): in the carry-over bank, planned beyond the steps seen, or of
        a vehicle LCEW warned that has been neither an ego nor taken as absent."""
        planned = sum(1 for vid, plan in self._plan.items() for u, _, _ in plan if u >= self._seen[vid])
        waiting = sum(
            len(g) for vid, g in self._episodes.items() if vid not in self._seen and vid not in self._absent
        )
        return planned + sum(len(rest) for rest in self._bank) + waiting

    def plan(self, vid: str) -> list[Episode]:
        """The source's warning sequence of ``vid`` (episodes with their gaps, in order), shifted
        to a start drawn from (seed, vehicle id) within its LC window."""
        g = self._episodes.get(vid)
        if g is None:
            return []
        lengths = g["steps"].to_numpy(dtype=int)
        starts = np.round(g["start"].to_numpy(dtype=float) / self.step_s).astype(np.int64)
        offsets = [0]  # each episode's first step after the sequence's first; never overlapping
        for k in range(1, len(lengths)):
            offsets.append(
                max(offsets[-1] + int(starts[k] - starts[k - 1]), offsets[-1] + int(lengths[k - 1]))
            )
        window = int(g["window_steps"].iloc[0])
        if offsets[-1] + lengths[-1] > window:  # the source's LC process paused: squeeze the gaps
            gaps = np.diff(offsets) - lengths[:-1]
            free = max(window - int(lengths.sum()), 0)
            # at least one step apart where the window allows: touching episodes would merge
            least = 1 if free >= len(gaps) else 0
            gaps = least + np.floor(gaps * (free - least * len(gaps)) / max(int(gaps.sum()), 1)).astype(
                np.int64
            )
            offsets = np.concatenate([[0], np.cumsum(lengths[:-1] + gaps)]).tolist()
        span = int(offsets[-1] + lengths[-1])
        rng = np.random.default_rng([self.seed, zlib.crc32(vid.encode()), 0x91AC])
        start = int(rng.integers(0, max(window - span, 0) + 1))
        return [(start + int(u), int(n), str(loc)) for u, n, loc in zip(offsets, lengths, g["location"])]

    def _bank_absent(self) -> None:
        """The whole sequence of each vehicle LCEW warned ``late_s`` ago that has not been an
        ego here goes to the bank."""
        now_s = self._start_s + (self._frame - 1) * self.step_s
        while self._due and self._due[0][0] < now_s:
            vid = self._due.pop(0)[1]
            if vid in self._seen:
                continue
            plan = self.plan(vid)
            self._bank.append([(u - plan[0][0], n, loc) for u, n, loc in plan])
            self._absent.add(vid)
            self.carried += len(plan)

    def _carry_over(self, egos: list[str]) -> None:
        """The episodes not yet begun of vehicles no longer egos for ``pause_steps`` go to the
        bank (a running one counts as given); the bank's rests go to egos with nothing pending,
        drawn from (seed, frame), starting now."""
        self._bank_absent()
        now = set(egos)
        for vid in self._last_egos - now:
            if any(e[0] >= self._seen[vid] for e in self._plan[vid]):
                self._away[vid] = 0
        for vid in sorted(self._away):
            if vid in now:
                del self._away[vid]
                continue
            self._away[vid] += 1
            if self._away[vid] < self.pause_steps:
                continue
            del self._away[vid]
            k = self._seen[vid]
            rest = [e for e in self._plan[vid] if e[0] >= k]
            base = rest[0][0]
            self._bank.append([(u - base, n, loc) for u, n, loc in rest])
            self.carried += len(rest)
            self._plan[vid] = [e for e in self._plan[vid] if e[0] < k]
        self._last_egos = now
        if not self._bank:
            return
        # nothing pending, and not warned in the last step either (the rest would merge into it)
        free = [v for v in egos if not any(u + n >= self._seen[v] for u, n, _ in self._plan[v])]
        if not free:
            return
        rng = np.random.default_rng([self.seed, self._frame, 0xCA77])
        for vid in rng.permutation(free)[: len(self._bank)].tolist():
            rest, k = self._bank.pop(0), self._seen[vid]
            self._plan[vid] = self._plan[vid] + [(k + u, n, loc) for u, n, loc in rest]

    def step(self, states, egos) -> dict[int, WarningDecision]:
        self._frame += 1
        names = [self._names[ego] for ego in egos]
        for vid in names:
            if vid not in self._seen:  # an absent vehicle's sequence was given to others
                self._seen[vid], self._plan[vid] = 0, [] if vid in self._absent else self.plan(vid)
        self._carry_over(names)
        out = {}
        for ego, vid in zip(egos, names):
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
