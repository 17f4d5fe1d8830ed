"""Lanelet2 maps (the INTERACTION dataset's map format) through the ``lanelet2`` library.

Two flavours occur, both read into the same :class:`LaneletMap`:

* ``.osm``: nodes carry ``lat`` / ``lon``; positions are their projection with lanelet2's
  ``UtmProjector`` at an origin (INTERACTION: ``Origin(0, 0)``, which gives the trackfiles'
  x / y). ``local_x`` / ``local_y`` tags, where present, are ignored (as lanelet2 does);
* ``.osm_xy``: nodes carry plain ``x`` / ``y`` attributes (metres) and the root element is
  ``<osm_xy>`` (INTERACTION's files; ``<osm>`` is accepted too). lanelet2 has no reader for it,
  so the nodes get the lat / lon that project to those x / y, the root becomes ``<osm>`` (lanelet2
  reads nothing under another root), and lanelet2 loads that.

lanelet2 parses the file, orients each lanelet's boundaries in its driving direction, and its
routing graph gives the lane relations (left / right neighbours, whether a lane change is
allowed or not, successors, predecessors). Own code remains only where the library lacks
something: error messages that name file and node, the ``.osm_xy`` conversion, and writing
(lanelet2 writes maps from its own objects; the SUMO exporter builds plain polylines).
"""

from __future__ import annotations

import logging
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lcew.errors import DataError

log = logging.getLogger(__name__)

MAP_SUFFIXES = (".osm", ".osm_xy")
#: INTERACTION's projection origin (lat, lon)
DEFAULT_ORIGIN = (0.0, 0.0)


@dataclass
class Lanelet:
    id: int
    left: np.ndarray  # (n, 2) left boundary in the driving direction, metres
    right: np.ndarray  # (m, 2) right boundary, likewise
    tags: dict[str, str] = field(default_factory=dict)


@dataclass
class LaneletMap:
    lanelets: dict[int, Lanelet]
    #: lane relations of lanelet2's routing graph (vehicle rules): the neighbour on each side,
    #: whether a lane change to it is allowed or not, and the lanelets that follow / precede
    left_of: dict[int, int] = field(default_factory=dict)
    right_of: dict[int, int] = field(default_factory=dict)
    successors: dict[int, list[int]] = field(default_factory=dict)
    predecessors: dict[int, list[int]] = field(default_factory=dict)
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


def projector(origin: tuple[float, float] = DEFAULT_ORIGIN):
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    return UtmProjector(Origin(float(origin[0]), float(origin[1])))


# ----------------------------------------------------------------------------- reading


def _node_float(el: ET.Element, key: str, path: Path, nid: str) -> float:
    try:
        value = float(el.get(key))
    except (TypeError, ValueError):
        raise DataError(
            f"node {nid} has a missing or non-numeric '{key}' ({el.get(key)!r})", file=str(path), field=key
        ) from None
    if not np.isfinite(value):
        raise DataError(f"node {nid} has a non-finite '{key}'", file=str(path), field=key)
    return value


def _prepared_osm(path: Path, origin: tuple[float, float]) -> ET.ElementTree:
    """The map as lanelet2 reads it: checked node coordinates (lat/lon; x/y of an ``.osm_xy``
    turned into the lat/lon that project onto them), and lanelet tags the routing graph needs
    filled where a map leaves them out (subtype road, one way: drone maps draw each lanelet in
    its traffic direction)."""
    try:
        tree = ET.parse(path)
    except (ET.ParseError, OSError) as exc:
        raise DataError(f"cannot parse map: {exc}", file=str(path)) from exc
    root = tree.getroot()
    xy_flavour = path.suffix == ".osm_xy"
    expected = ("osm_xy", "osm") if xy_flavour else ("osm",)
    if root.tag not in expected:
        raise DataError(
            f"root element <{root.tag}> is not a lanelet2 map's (<{'> or <'.join(expected)}>)",
            file=str(path),
            field="root",
        )
    # lanelet2's reader looks for <osm>: under INTERACTION's <osm_xy> root it finds no lanelets
    root.tag = "osm"
    proj = projector(origin) if xy_flavour else None
    for el in root.iter("node"):
        nid = el.get("id")
        if xy_flavour:
            from lanelet2.core import BasicPoint3d

            x, y = _node_float(el, "x", path, nid), _node_float(el, "y", path, nid)
            gps = proj.reverse(BasicPoint3d(x, y, 0.0))
            el.set("lat", repr(gps.lat))
            el.set("lon", repr(gps.lon))
        else:
            if el.get("lat") is None and el.get("x") is not None:
                raise DataError(
                    f"node {nid} has x/y but no lat/lon: name the file .osm_xy", file=str(path), field="lat"
                )
            _node_float(el, "lat", path, nid)
            _node_float(el, "lon", path, nid)
    node_ids = {el.get("id") for el in root.iter("node")}
    for way in root.iter("way"):
        for nd in way.findall("nd"):
            if nd.get("ref") not in node_ids:
                raise DataError(
                    f"way {way.get('id')} refers to node {nd.get('ref')}, which the map does not have",
                    file=str(path),
                    field="way",
                )
    n_lanelets = 0
    for rel in root.iter("relation"):
        tags = {t.get("k"): t for t in rel.findall("tag")}
        if tags.get("type") is None or tags["type"].get("v") != "lanelet":
            continue
        n_lanelets += 1
        roles = {m.get("role") for m in rel.findall("member") if m.get("type") == "way"}
        if not {"left", "right"} <= roles:
            raise DataError(
                f"lanelet {rel.get('id')} has no '{'left' if 'left' not in roles else 'right'}' boundary way",
                file=str(path),
                field="relation",
            )
        for key, value in (("subtype", "road"), ("location", "urban"), ("one_way", "yes")):
            if key not in tags:
                ET.SubElement(rel, "tag", k=key, v=value)
    if n_lanelets == 0:
        raise DataError(
            "map has no lanelets (no relation tagged type=lanelet)", file=str(path), field="relation"
        )
    return tree


def read_lanelet2(path: str | os.PathLike, origin: tuple[float, float] = DEFAULT_ORIGIN) -> LaneletMap:
    """Read a lanelet2 map (``.osm`` with lat/lon, projected at ``origin``, or ``.osm_xy``)."""
    import lanelet2

    path = Path(path)
    if path.suffix not in MAP_SUFFIXES:
        raise DataError(
            f"not a lanelet2 map ({', '.join(MAP_SUFFIXES)})", file=str(path), field="data.map_file"
        )
    tree = _prepared_osm(path, origin)
    relations = sum(
        1
        for rel in tree.getroot().iter("relation")
        if any(t.get("k") == "type" and t.get("v") == "lanelet" for t in rel.findall("tag"))
    )
    with tempfile.TemporaryDirectory() as tmp:
        prepared = Path(tmp) / "map.osm"
        tree.write(prepared, encoding="utf-8", xml_declaration=True)
        ll_map, errors = lanelet2.io.loadRobust(str(prepared), projector(origin))
    if errors:
        log.warning("%s: lanelet2 reports %d problem(s), e.g. %s", path, len(errors), errors[0])
    lanelets = {}
    for ll in ll_map.laneletLayer:
        left = np.array([[p.x, p.y] for p in ll.leftBound], dtype=float)
        right = np.array([[p.x, p.y] for p in ll.rightBound], dtype=float)
        if len(left) < 2 or len(right) < 2:
            raise DataError(f"lanelet {ll.id} has a boundary of fewer than 2 points", file=str(path))
        tags = {k: str(v) for k, v in ll.attributes.items()}
        lanelets[int(ll.id)] = Lanelet(int(ll.id), left, right, tags)
    if not lanelets:
        first = f" (its first problem: {errors[0]})" if errors else ""
        raise DataError(
            f"lanelet2 loaded none of the map's {relations} lanelet relation(s){first}",
            file=str(path),
            field="relation",
        )
    return LaneletMap(lanelets, *_relations(ll_map), source=str(path))


def _relations(ll_map) -> tuple[dict, dict, dict, dict]:
    """Neighbours, successors and predecessors from lanelet2's routing graph (vehicles)."""
    import lanelet2
    from lanelet2.traffic_rules import Locations, Participants

    rules = lanelet2.traffic_rules.create(Locations.Germany, Participants.Vehicle)
    graph = lanelet2.routing.RoutingGraph(ll_map, rules)
    left_of, right_of, succ, pred = {}, {}, {}, {}
    for ll in ll_map.laneletLayer:
        lid = int(ll.id)
        # a neighbour whether or not its boundary may be crossed (solid lines are still lanes)
        left = graph.left(ll) or graph.adjacentLeft(ll)
        right = graph.right(ll) or graph.adjacentRight(ll)
        if left is not None:
            left_of[lid] = int(left.id)
        if right is not None:
            right_of[lid] = int(right.id)
        succ[lid] = sorted(int(x.id) for x in graph.following(ll))
        pred[lid] = sorted(int(x.id) for x in graph.previous(ll))
    return left_of, right_of, succ, pred


# ----------------------------------------------------------------------------- writing


def write_lanelet2(
    lanelets: list[tuple[int, int, dict[str, str]]],
    boundaries: dict[int, tuple[np.ndarray, dict[str, str]]],
    path: str | os.PathLike,
    origin: tuple[float, float] = DEFAULT_ORIGIN,
) -> None:
    """Write a lanelet2 ``.osm`` map as INTERACTION's are: nodes with the lat/lon that
    lanelet2's ``UtmProjector`` at ``origin`` projects onto the given x/y (``local_x`` /
    ``local_y`` tags beside them, for people and other tools).

    ``boundaries`` maps a way id to its points and tags; ``lanelets`` lists
    ``(left way id, right way id, tags)`` — shared boundaries are one way, and ways that meet
    share their end node, as in lanelet2.
    """
    from lanelet2.core import BasicPoint3d

    proj = projector(origin)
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
                gps = proj.reverse(BasicPoint3d(key[0], key[1], 0.0))
                node = ET.SubElement(
                    root,
                    "node",
                    id=str(next_id),
                    visible="true",
                    version="1",
                    lat=repr(gps.lat),
                    lon=repr(gps.lon),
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
