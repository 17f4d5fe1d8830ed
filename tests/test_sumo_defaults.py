"""The calibration's table of SUMO defaults (the "true" value of a parameter the scenario
leaves unset) read from SUMO itself, not assumed: lane-change attributes through libsumo's
getParameter, W99's cc2 — which TraCI does not report — by simulation: a follower without cc2
drives exactly as one with the tabled value, and not as with VISSIM's 4.0."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import straight_road
from lcew.simulation.calibration import SUMO_DEFAULTS


def _follower_trace(tmp: Path, cc2: float | None) -> np.ndarray:
    import libsumo

    net = straight_road(tmp)
    extra = "" if cc2 is None else f' cc2="{cc2}"'
    routes = tmp / f"r{cc2}.rou.xml"
    routes.write_text(
        '<routes><vType id="lead" maxSpeed="8"/>'
        f'<vType id="w99" carFollowModel="W99" laneChangeModel="SL2015"{extra}/>'
        '<route id="r" edges="ab"/>'
        '<vehicle id="l" type="lead" route="r" depart="0" departPos="60" departSpeed="8"/>'
        '<vehicle id="f" type="w99" route="r" depart="0" departPos="0" departSpeed="25"/></routes>'
    )
    libsumo.start(
        ["sumo", "-n", str(net), "-r", str(routes), "--step-length", "0.1", "--no-step-log", "--no-warnings"]
    )
    try:
        trace = []
        for _ in range(600):
            libsumo.simulationStep()
            trace.append(libsumo.vehicle.getLanePosition("f"))
        lane_change = {
            key: float(libsumo.vehicle.getParameter("f", f"laneChangeModel.{key}"))
            for key in ("lcAssertive", "lcCooperative", "lcSpeedGain")
        }
    finally:
        libsumo.close()
    return np.array(trace), lane_change


def test_the_tabled_sumo_defaults_are_sumos(tmp_path):
    unset, lane_change = _follower_trace(tmp_path, None)
    tabled, _ = _follower_trace(tmp_path, SUMO_DEFAULTS["drivers.vtype_attributes.cc2"])
    vissim, _ = _follower_trace(tmp_path, 4.0)
    np.testing.assert_array_equal(unset, tabled)  # SUMO's own cc2 is the tabled one
    assert np.abs(unset - vissim).max() > 0.5  # ... and cc2 changes how the follower drives
    for key, value in lane_change.items():
        assert SUMO_DEFAULTS[f"drivers.vtype_attributes.{key}"] == pytest.approx(value), key
