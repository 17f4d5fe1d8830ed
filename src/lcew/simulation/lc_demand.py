"""The demand's lane-change parts carried out in SUMO: each driver's gap acceptance at its
departure, and under an LC share (``scenario.demand.lc_share``, the paper's penetration as
demand) the mainline drivers who keep their lane and those asked to change it.

SUMO's trips carry no lane-change parameters per vehicle, so :class:`DemandRoles` sets them
through TraCI as each vehicle departs (the record and simulate stages both step their runs
with :class:`lcew.simulation.runner.SumoRun`, which calls it).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lcew.simulation.scenario import ROLE_CHANGE, ROLE_KEEP

#: SL2015's gap acceptance: the required front and rear gaps are divided by this
LC_ASSERTIVE = "laneChangeModel.lcAssertive"
#: SUMO lane-change mode bits 2-7: cooperative, speed-gain and keep-right changes (the
#: discretionary ones); bits 0-1 (strategic changes, e.g. the merge) stay as they are
DISCRETIONARY_LC_BITS = 0b1111_1100


class DemandRoles:
    """What :func:`lcew.simulation.scenario.demand_schedule` drew for each vehicle, applied.

    * at departure: the driver's ``lcAssertive``; a mainline driver under an LC share (``keep``
      and ``change``) loses its discretionary lane changes (lane-change mode bits 2-7): it
      changes lanes only when asked, so that its one change falls where it was drawn, on the
      segment (a free change on the lead-in would be neither measured nor warned);
    * a ``change`` driver on a mainline lane is asked, once, as it passes ``lc_at_m``, to move
      to the neighbouring mainline lane (the outermost mainline lane moves in, the others out)
      for ``request_s``; SL2015 carries it out when its gap acceptance allows.
    """

    def __init__(self, schedule: pd.DataFrame, *, mainline_lanes: int, request_s: float):
        vehicles = schedule["vehicle"].to_numpy()
        self.assertive = dict(zip(vehicles, schedule["lc_assertive"].to_numpy(dtype=float)))
        role = schedule["role"].to_numpy()
        self.keep = set(vehicles[role == ROLE_KEEP])
        change = role == ROLE_CHANGE
        self.change_at = dict(zip(vehicles[change], schedule["lc_at_m"].to_numpy(dtype=float)[change]))
        self.mainline_lanes, self.request_s = mainline_lanes, request_s
        self.requested: dict[str, float] = {}  # vehicle -> when it was asked to change

    def on_depart(self, traci, vid: str) -> None:
        if vid in self.assertive:
            traci.vehicle.setParameter(vid, LC_ASSERTIVE, f"{self.assertive[vid]:.4f}")
        if vid in self.keep or vid in self.change_at:
            traci.vehicle.setLaneChangeMode(
                vid, traci.vehicle.getLaneChangeMode(vid) & ~DISCRETIONARY_LC_BITS
            )

    def step(self, traci, t: float, ids: list[str], x: np.ndarray, lanes: np.ndarray) -> None:
        """Ask the ``change`` drivers that passed their point (lanes counted from the median)."""
        if not self.change_at:
            return
        for i, vid in enumerate(ids):
            at = self.change_at.get(vid)
            if at is None or x[i] < at or not 0 <= lanes[i] < self.mainline_lanes:
                continue
            del self.change_at[vid]
            # SUMO's index offset: +1 is one lane to the left (towards the median)
            offset = 1 if lanes[i] == self.mainline_lanes - 1 else -1
            traci.vehicle.changeLaneRelative(vid, offset, self.request_s)
            self.requested[vid] = t
