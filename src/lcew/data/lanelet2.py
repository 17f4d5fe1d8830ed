"""Plain helpers over lanelet2 maps in OSM XML (the INTERACTION dataset's map format).

A lanelet is a relation with a ``left`` and a ``right`` member way (its lane boundaries);
ways list nodes. Two node flavours occur: ``.osm`` files whose nodes carry ``local_x`` /
``local_y`` tags (metres in the map frame), and ``.osm_xy`` files whose nodes have plain
``x`` / ``y`` attributes. Both read into the same :class:`LaneletMap`.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lcew.errors import DataError

#: metres per degree used for the nominal lat/lon written beside local_x/local_y
#: (readers use the local coordinates; lat/lon only keeps JOSM and lanelet2 tools happy)
_M_PER_DEG = 111_319.49


@dataclass
class Way:
    id: int
    points: np.ndarray  # (n, 2) x, y in metres
    tags: dict[str, str] = field(default_factory=dict)


@dataclass
class Lanelet:
    id: int
    left: Way
    right: Way
    tags: dict[str, str] = field(default_factory=dict)


@dataclass
class LaneletMap:
    lanelets: dict[int, Lanelet]
    source: str = ""


def resample_polyline(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly spaced by arc length along a polyline."""
    points = np.asarray(points, dtype=float)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return np.repeat(points[:1], n, axis=0)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])])


# ----------------------------------------------------------------------------- reading


def read_lanelet2(path: str | os.PathLike) -> LaneletMap:
    """Read a lanelet2 OSM map (``.osm`` with local_x/local_y tags, or ``.osm_xy``)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise DataError(f"cannot parse map: {exc}", file=str(path)) from exc

    nodes: dict[int, tuple[float, float]] = {}
    for el in root.iter("node"):
        nid = int(el.get("id"))
        tags = {t.get("k"): t.get("v") for t in el.findall("tag")}
        try:
            if "local_x" in tags and "local_y" in tags:
                nodes[nid] = (float(tags["local_x"]), float(tags["local_y"]))
            elif el.get("x") is not None and el.get("y") is not None:
                nodes[nid] = (float(el.get("x")), float(el.get("y")))
            else:
                raise DataError(
                    f"node {nid} has neither local_x/local_y tags nor x/y attributes",
                    file=str(path),
                    field="node",
                )
        except ValueError as exc:
            raise DataError(
                f"node {nid} has a non-numeric coordinate ({exc})", file=str(path), field="node"
            ) from exc

    ways: dict[int, Way] = {}
    for el in root.iter("way"):
        wid = int(el.get("id"))
        refs = [int(nd.get("ref")) for nd in el.findall("nd")]
        missing = [r for r in refs if r not in nodes]
        if missing:
            raise DataError(f"way {wid} references unknown node {missing[0]}", file=str(path), field="way")
        ways[wid] = Way(
            wid,
            np.array([nodes[r] for r in refs], dtype=float).reshape(-1, 2),
            {t.get("k"): t.get("v") for t in el.findall("tag")},
        )

    lanelets: dict[int, Lanelet] = {}
    for el in root.iter("relation"):
        tags = {t.get("k"): t.get("v") for t in el.findall("tag")}
        if tags.get("type") != "lanelet":
            continue
        rid = int(el.get("id"))
        members = {m.get("role"): int(m.get("ref")) for m in el.findall("member") if m.get("type") == "way"}
        for role in ("left", "right"):
            if members.get(role) not in ways:
                raise DataError(
                    f"lanelet {rid} has no valid '{role}' boundary way", file=str(path), field="relation"
                )
        lanelets[rid] = Lanelet(rid, ways[members["left"]], ways[members["right"]], tags)
    if not lanelets:
        raise DataError(
            "map has no lanelets (no relation tagged type=lanelet)", file=str(path), field="relation"
        )
    return LaneletMap(lanelets, source=str(path))


# ----------------------------------------------------------------------------- writing


def write_lanelet2(
    lanelets: list[tuple[int, int, dict[str, str]]],
    boundaries: dict[int, tuple[np.ndarray, dict[str, str]]],
    path: str | os.PathLike,
) -> None:
    """Write a lanelet2 OSM file with local_x/local_y tags on every node.

    ``boundaries`` maps a way id to its points and tags; ``lanelets`` lists
    ``(left way id, right way id, tags)`` — shared boundaries are one way, as in lanelet2.
    """
    root = ET.Element("osm", version="0.6", generator="lcew")
    node_ids: dict[tuple[float, float], int] = {}
    way_elems = []
    next_id = 1
    for wid, (points, tags) in boundaries.items():
        refs = []
        for x, y in np.round(np.asarray(points, dtype=float), 3):
            key = (float(x), float(y))
            if key not in node_ids:
                node_ids[key] = next_id
                node = ET.SubElement(
                    root,
                    "node",
                    id=str(next_id),
                    visible="true",
                    version="1",
                    lat=f"{y / _M_PER_DEG:.10f}",
                    lon=f"{x / _M_PER_DEG:.10f}",
                )
                ET.SubElement(node, "tag", k="local_x", v=f"{x:.3f}")
                ET.SubElement(node, "tag", k="local_y", v=f"{y:.3f}")
                next_id += 1
            refs.append(node_ids[key])
        way_elems.append((wid, refs, tags))
    for wid, refs, tags in way_elems:
        way = ET.SubElement(root, "way", id=str(wid), visible="true", version="1")
        for r in refs:
            ET.SubElement(way, "nd", ref=str(r))
        for k, v in tags.items():
            ET.SubElement(way, "tag", k=k, v=v)
    rel_id = max(boundaries, default=0) + 1000
    for left, right, tags in lanelets:
        rel = ET.SubElement(root, "relation", id=str(rel_id), visible="true", version="1")
        ET.SubElement(rel, "member", type="way", ref=str(left), role="left")
        ET.SubElement(rel, "member", type="way", ref=str(right), role="right")
        for k, v in {"type": "lanelet", **tags}.items():
            ET.SubElement(rel, "tag", k=k, v=v)
        rel_id += 1
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
