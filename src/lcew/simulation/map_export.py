"""Export the SUMO network of the analysis segment as a lanelet2-style OSM map.

Each SUMO lane becomes a lanelet; the boundaries of one edge's lanes are shared ways, and
lanelets of consecutive edges share their end nodes, as in the INTERACTION maps. Line types
follow SUMO's lane-change permissions: solid where passenger cars may not cross.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lcew.data.lanelet2 import write_lanelet2


def _extend_to_nodes(shape: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Stretch a lane's first and last segment to the projections of its edge's nodes.

    netconvert shortens lanes by the junction size; lanelets of consecutive edges meet.
    """
    shape = shape.copy()
    for idx, nxt, node in ((0, 1, start), (-1, -2, end)):
        direction = shape[idx] - shape[nxt]
        direction /= np.linalg.norm(direction)
        shape[idx] = shape[idx] + direction * np.dot(node - shape[idx], direction)
    return shape


def _offset(shape: np.ndarray, dist: float) -> np.ndarray:
    """Polyline offset by ``dist`` to the left (positive) using per-vertex mean normals."""
    d = np.diff(shape, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    normals = np.column_stack([-d[:, 1], d[:, 0]])
    vertex_normals = np.vstack([normals[:1], normals[:-1] + normals[1:], normals[-1:]])
    vertex_normals /= np.linalg.norm(vertex_normals, axis=1, keepdims=True)
    # keep the offset distance exact at bends (miter)
    cos_half = np.ones(len(shape))
    cos_half[1:-1] = np.einsum("ij,ij->i", vertex_normals[1:-1], normals[1:])
    return shape + vertex_normals * (dist / cos_half)[:, None]


def export_lanelet2_map(net_file: str | Path, out_file: str | Path, edges: tuple[str, ...]) -> int:
    """Write ``edges`` of a SUMO network as lanelets; returns the number of lanelets."""
    import sumolib

    net = sumolib.net.readNet(str(net_file))
    permissions = _lane_change_permissions(net_file)
    boundaries: dict[int, tuple[np.ndarray, dict[str, str]]] = {}
    lanelets = []
    way_id = 1
    for edge_id in edges:
        edge = net.getEdge(edge_id)
        lanes = edge.getLanes()
        start = np.array(edge.getFromNode().getCoord(), dtype=float)
        end = np.array(edge.getToNode().getCoord(), dtype=float)
        # boundary k lies right of lane k (k = n: left of the last lane)
        ways = []
        for k in range(len(lanes) + 1):
            lane = lanes[min(k, len(lanes) - 1)]
            centre = _extend_to_nodes(np.array(lane.getShape(), dtype=float), start, end)
            half = lane.getWidth() / 2.0
            points = _offset(centre, -half if k < len(lanes) else half)
            outer = k in (0, len(lanes))
            crossable = not outer and (
                _allows_passenger(permissions[lanes[k - 1].getID()][0])
                and _allows_passenger(permissions[lanes[k].getID()][1])
            )
            tags = {"type": "line_thin", "subtype": "dashed" if crossable else "solid"}
            if outer:
                tags = {"type": "road_border"}
            boundaries[way_id] = (points, tags)
            ways.append(way_id)
            way_id += 1
        for k, lane in enumerate(lanes):
            lanelets.append(
                (
                    ways[k + 1],
                    ways[k],
                    {
                        "subtype": "highway",
                        "location": "nonurban",
                        "one_way": "yes",
                        "speed_limit": f"{lane.getSpeed() * 3.6:.0f}",
                        "sumo_lane": lane.getID(),
                    },
                )
            )
    write_lanelet2(lanelets, boundaries, out_file)
    return len(lanelets)


def _lane_change_permissions(net_file: str | Path) -> dict[str, tuple[str | None, str | None]]:
    """``changeLeft`` / ``changeRight`` vClass lists per lane (sumolib does not read them)."""
    import xml.etree.ElementTree as ET

    return {
        el.get("id"): (el.get("changeLeft"), el.get("changeRight"))
        for el in ET.parse(net_file).getroot().iter("lane")
    }


def _allows_passenger(vclasses: str | None) -> bool:
    # absent attribute = everyone may change; "all" likewise
    return vclasses is None or vclasses == "all" or "passenger" in vclasses.split()
