"""Drivers' perception–reaction time, the paper's *response time* (§4: 1.7 s without a
warning, 1.3 s with one), carried out on top of SUMO's car following.

SUMO's W99 and Krauss drivers answer a braking leader within one 0.1 s step: a perfect
driver, whom no warning can make faster. SUMO's own reaction-time parameters do not give a
delay of a chosen length (measured with SUMO 1.28, one leader braking 2.5 m/s^2 at 15 m/s,
12 seeds; docs/decisions.md, "Reaction time"): EIDM's ``treaction`` is the maximum of a
randomised action-point scheme and moved the follower's mean braking onset from 0.60 s
(``treaction=1.3``) to 0.71 s (1.7), 0.49 / 0.48 s without estimation errors; an
``actionStepLength`` only makes decisions rarer (onset 3.0 s at 1.3, 7.7 s at 1.7).

So the delay is explicit: a *stimulus* for a follower is its leader starting to brake
(deceleration crossing ``stimulus_decel``) or a new, closer leader in its lane (a cut-in or
merge). For its reaction time the follower goes on with the acceleration it had before the
stimulus, ignoring the leader (SUMO's safe speed off, the acceleration limits kept); then
SUMO's car following takes over again — braking as hard as the gap then needs, up to the
emergency deceleration. A warned driver's reaction time is the shorter one. A collision about
to happen is seen at once (a looming leader: TTC below ``release_ttc_s`` or the bumper gap
below ``release_gap_m``) and ends the delay early; without that, a 90-min recording of the
merge queue had 27 collisions, cars driven through their braking leaders.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: SUMO speed modes: all checks (default); all but the safe speed (the leader is not regarded)
SPEED_MODE_DEFAULT = 31
SPEED_MODE_IGNORE_LEADER = 30


@dataclass
class Delay:
    """One reaction in progress: ``until`` when SUMO's car following takes over again."""

    start: float
    until: float
    accel: float
    stimulus: str  # "brake" | "cut_in"


@dataclass
class ReactionDelays:
    """The delays of one SUMO run: call :meth:`step` after every simulation step with the
    vehicles' accelerations and their leaders; it commands SUMO for the next step."""

    unwarned_s: float
    warned_s: float
    stimulus_decel: float  # m/s^2: a leader braking harder than this is a stimulus
    look_ahead_m: float  # a leader farther away is no stimulus
    release_ttc_s: float  # a delay ends early when the TTC to the leader falls below this ...
    release_gap_m: float  # ... or the bumper gap below this
    active: dict[str, Delay] = field(default_factory=dict)
    warned: set[str] = field(default_factory=set)  # drivers whose reaction time is warned_s
    counts: dict[str, int] = field(default_factory=lambda: {"brake": 0, "cut_in": 0, "released": 0})
    onsets: list[tuple[float, str, str, float]] = field(default_factory=list)  # (t, vid, stimulus, delay)
    releases: list[float] = field(default_factory=list)  # when a looming collision ended a delay
    _leader: dict[str, tuple[str, float]] = field(default_factory=dict)
    _accel: dict[str, float] = field(default_factory=dict)
    _lane: dict[str, int] = field(default_factory=dict)

    def _looming(self, row: dict, vid: str, leaders, speed: np.ndarray) -> bool:
        leader, gap = leaders[row[vid]]
        if not leader or leader not in row:
            return False
        closing = speed[row[vid]] - speed[row[leader]]
        return gap < self.release_gap_m or (closing > 0 and gap / closing < self.release_ttc_s)

    def cancel(self, traci, vid: str) -> None:
        """End ``vid``'s delay now (a warning reaction takes over the driver)."""
        if self.active.pop(vid, None) is not None:
            traci.vehicle.setSpeedMode(vid, SPEED_MODE_DEFAULT)

    def reaction_time(self, vid: str) -> float:
        return self.warned_s if vid in self.warned else self.unwarned_s

    def stimuli(
        self, ids: list[str], accel: np.ndarray, leaders: list[tuple[str, float]], lanes: np.ndarray
    ) -> list[tuple[str, str]]:
        """(follower, stimulus) of this step, from the previous step's leaders and accelerations."""
        now_accel = dict(zip(ids, accel.tolist()))
        found = []
        lanes = lanes.tolist()
        for vid, (leader, gap), lane in zip(ids, leaders, lanes):
            if not leader or gap > self.look_ahead_m or vid in self.active:
                continue
            before_leader, before_gap = self._leader.get(vid, ("", np.inf))
            if leader != before_leader:
                # a closer vehicle entered the lane ahead; the follower's own lane change is no
                # surprise (it chose the gap), nor is a leader that was already ahead
                if self._lane.get(vid) == lane and gap < before_gap:
                    found.append((vid, "cut_in"))
                continue
            a_now, a_before = now_accel.get(leader), self._accel.get(leader)
            if a_now is not None and a_before is not None:
                if a_now < -self.stimulus_decel <= a_before:
                    found.append((vid, "brake"))
        self._leader = dict(zip(ids, leaders))
        self._accel = now_accel
        self._lane = dict(zip(ids, lanes))
        return found

    def step(
        self,
        traci,
        t: float,
        ids: list[str],
        accel: np.ndarray,
        leaders: list[tuple[str, float]],
        lanes: np.ndarray,
        speed: np.ndarray,
        busy: set[str] = frozenset(),
    ) -> None:
        """Release the delays that are over or whose collision looms, start one for each new
        stimulus (``busy``: drivers under a commanded warning reaction, who get none)."""
        present = set(ids)
        if self.active:
            row = {v: i for i, v in enumerate(ids)}
        for vid, delay in list(self.active.items()):
            if vid not in present:
                del self.active[vid]
                continue
            looming = self._looming(row, vid, leaders, speed)
            if delay.until <= t + 1e-9 or looming:
                del self.active[vid]
                if looming and delay.until > t + 1e-9:
                    self.counts["released"] += 1
                    self.releases.append(t)
                traci.vehicle.setSpeedMode(vid, SPEED_MODE_DEFAULT)
        for vid, stimulus in self.stimuli(ids, accel, leaders, lanes):
            if vid in busy:  # acting on a warning already (a commanded reaction)
                continue
            # SUMO moved everyone in this step from the previous step's states: the follower
            # has not answered the stimulus yet, and holds the acceleration it had
            hold = self._accel[vid]  # this step's, which stimuli() just kept
            delay = self.reaction_time(vid)
            self.active[vid] = Delay(t, t + delay, hold, stimulus)
            self.counts[stimulus] += 1
            self.onsets.append((t, vid, stimulus, delay))
            traci.vehicle.setSpeedMode(vid, SPEED_MODE_IGNORE_LEADER)
            traci.vehicle.setAcceleration(vid, hold, delay)
        self.warned &= present


def leader_of(subscription: dict, leader_var: int) -> tuple[str, float]:
    """(leader id or "", gap in m) from one vehicle's subscription results."""
    found = subscription.get(leader_var)
    if not found or not found[0]:
        return "", float("inf")
    return found[0], float(found[1])
