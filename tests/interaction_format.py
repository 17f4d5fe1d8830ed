"""Map files written the way INTERACTION's are, independently of the project's own writer.

What the real files look like (the dataset's ``maps/`` folder):

* ``.osm``: ``<osm>`` root; ``<node id lat lon>`` only (the projection of the trackfiles' x / y
  by lanelet2's ``UtmProjector`` at ``Origin(0, 0)``), no x / y;
* ``.osm_xy``: ``<osm_xy>`` root; ``<node id x y>`` in metres, no lat / lon;
* ``<way>``s of ``<nd ref>`` with tags ``type`` (line_thin, curbstone, virtual, ...) and
  ``subtype`` (dashed, solid); a boundary shared by two lanelets is one way;
* ``<relation>``s with ``<member type="way" role="left|right">`` and tags ``type=lanelet``,
  ``subtype``, ``location``, ``one_way``, ``region``;
* few vertices on straight stretches and kinks of several degrees where a road bends.

A map here is a dict ``way id -> (points (n, 2), tags)`` plus lanelets ``(left way, right way)``;
ways that meet share their end node (by coordinates), as in the real files.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np


def _nodes_and_ways(ways: dict[int, tuple[np.ndarray, dict]]):
    coords: dict[tuple[float, float], int] = {}
    refs = {}
    for wid, (pts, _) in ways.items():
        ids = []
        for x, y in np.asarray(pts, dtype=float):
            key = (round(float(x), 4), round(float(y), 4))
            if key not in coords:
                coords[key] = 1000 + len(coords)
            ids.append(coords[key])
        refs[wid] = ids
    return coords, refs


def write_map(path, ways, lanelets, *, flavour: str, first_relation_id: int = 5000):
    """Write ``flavour`` ``"osm_xy"`` (x / y, ``<osm_xy>`` root) or ``"osm"`` (lat / lon by
    lanelet2's projector at the origin, ``<osm>`` root)."""
    coords, refs = _nodes_and_ways(ways)
    root = ET.Element("osm_xy" if flavour == "osm_xy" else "osm", generator="INTERACTION-like")
    if flavour == "osm":
        from lanelet2.core import BasicPoint3d
        from lanelet2.io import Origin
        from lanelet2.projection import UtmProjector

        proj = UtmProjector(Origin(0.0, 0.0))
    for (x, y), nid in coords.items():
        if flavour == "osm_xy":
            ET.SubElement(root, "node", id=str(nid), x=f"{x:.4f}", y=f"{y:.4f}", visible="true", version="1")
        else:
            gps = proj.reverse(BasicPoint3d(x, y, 0.0))
            ET.SubElement(
                root, "node", id=str(nid), lat=f"{gps.lat:.11f}", lon=f"{gps.lon:.11f}", visible="true"
            )
    for wid, (_, tags) in ways.items():
        way = ET.SubElement(root, "way", id=str(wid), visible="true", version="1")
        for r in refs[wid]:
            ET.SubElement(way, "nd", ref=str(r))
        for k, v in tags.items():
            ET.SubElement(way, "tag", k=k, v=v)
    for n, (left, right) in enumerate(lanelets):
        rel = ET.SubElement(root, "relation", id=str(first_relation_id + n), visible="true", version="1")
        ET.SubElement(rel, "member", type="way", ref=str(left), role="left")
        ET.SubElement(rel, "member", type="way", ref=str(right), role="right")
        for k, v in (
            ("location", "nonurban"),
            ("one_way", "yes"),
            ("region", "de"),
            ("subtype", "highway"),
            ("type", "lanelet"),
        ):
            ET.SubElement(rel, "tag", k=k, v=v)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)
    return path


DASHED = {"type": "line_thin", "subtype": "dashed"}
SOLID = {"type": "line_thin", "subtype": "solid"}
CURB = {"type": "curbstone", "subtype": "high"}


def seg(x0, y0, x1, y1, n=2):
    return np.column_stack([np.linspace(x0, x1, n), np.linspace(y0, y1, n)])


def converging_merge(w=3.5):
    """A German-style merge: lane 0 (lanelets 1 -> 2 -> 3, reference) and lane 1 beside it,
    whose second lanelet (the taper, 100-200 m) continues lane 1 and ends converging onto lane
    0's cross-section, so that lanelet2 makes lane 0's downstream lanelet its successor. Its
    left boundary is its own way along lane 0's right border (100-170 m), not a shared one.

    Returns (ways, lanelets, ids) with ids = dict(upstream=, taper=, lane0=[...])."""
    ways = {
        101: (seg(0, 0, 100, 0, 5), CURB),  # lane 0 left border, three sections
        102: (seg(100, 0, 200, 0, 5), CURB),
        103: (seg(200, 0, 300, 0, 5), CURB),
        111: (seg(0, -w, 100, -w, 5), DASHED),  # lane 0 right = lane 1 left, upstream (shared)
        112: (seg(100, -w, 200, -w, 5), SOLID),  # lane 0 right, beside the taper
        113: (seg(200, -w, 300, -w, 5), CURB),
        121: (seg(0, -2 * w, 100, -2 * w, 5), CURB),  # lane 1 right, upstream
        # the taper: left along lane 0's border to 170 m, then both boundaries converge onto
        # lane 0's cross-section at 200 m (lanelet2: taper -> lanelet 3)
        131: (np.vstack([seg(100, -w, 170, -w, 4), [[200, 0.0]]]), DASHED),
        132: (np.vstack([seg(100, -2 * w, 170, -2 * w, 4), [[200, -w]]]), CURB),
    }
    lanelets = [(101, 111), (102, 112), (103, 113), (111, 121), (131, 132)]
    return ways, lanelets, {"lane0": [5000, 5001, 5002], "upstream": 5003, "taper": 5004}


def kinked_curve(radius=250.0, vertex_every_m=20.0, length=300.0, w=3.5, lanes=2):
    """A road bending left drawn with few vertices: a kink of ``vertex_every_m / radius`` rad
    (4.6 degrees by default) at every vertex, as real lanelet borders have. Returns ways,
    lanelets and the arc function of the lane centres ``centre(lane, s) -> (xy, heading)``."""
    n = int(length / vertex_every_m) + 1
    theta = np.linspace(0.0, length / radius, n)

    def arc(r, th):
        return np.column_stack([r * np.sin(th), radius - r * np.cos(th)])

    ways = {
        200 + k: (arc(radius + k * w, theta), CURB if k in (0, lanes) else DASHED) for k in range(lanes + 1)
    }
    lanelets = [(200 + k, 201 + k) for k in range(lanes)]

    def centre(lane, s):
        r = radius + (lane + 0.5) * w
        th = np.asarray(s) / radius
        return arc(r, th), th

    return ways, lanelets, centre
