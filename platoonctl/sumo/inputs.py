"""Read a SUMO scenario as its author wrote it (pure: XML only, no libsumo, nothing written).

``read_scenario(cfg)`` resolves the files a .sumocfg names (relative to its folder) and reads:

- the vTypes of the route and additional files (``refId`` chains and ``carFollowing-*`` child
  elements merged into plain attributes), their ``<param>`` children, vTypeDistributions;
- the demand: every ``<vehicle>``, ``<flow>`` and ``<trip>`` with its vType, its own
  ``platoonctl.type`` param and its edges (route, or from/via/to);
- the road: the demand's edges must form one chain of single-lane edges (junctions between
  them allowed); each edge and internal junction lane gets its offset along that chain, so a
  vehicle's distance along the road is ``offset[edge] + lane position``.  A road with any
  multi-lane edge is a corridor (``build_corridor``): the longest route's edges are the main
  line, the other edges (on- and off-ramps) branch from or merge into it, and every lane gets
  a lane key (``Road.lane_keys``) for the controller's one order per lane.

Every problem is a ``ScenarioError`` with one line naming the file, edge or element.
"""

from __future__ import annotations

import gzip
import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from platoonctl.errors import ScenarioError

TYPE_PARAM = "platoonctl.type"
DEFAULT_VTYPE = "DEFAULT_VEHTYPE"


def parse_xml(path: Path) -> ET.ElementTree:
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rb") as fh:
                return ET.parse(fh)
        return ET.parse(path)
    except ET.ParseError as exc:
        line, col = exc.position
        raise ScenarioError(f"{path}:{line}:{col}: malformed XML ({exc.msg})") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _cfg_files(cfg: Path, root: ET.Element, key: str) -> list[Path]:
    out: list[Path] = []
    for el in root.iter(key):
        val = el.get("value")
        if val:
            out += [cfg.parent / v.strip() for v in val.split(",") if v.strip()]
    return out


@dataclass(frozen=True)
class VType:
    """A user vType: its attributes (without id/refId), <param>s and car-following model."""

    id: str
    attrs: dict[str, str]
    params: dict[str, str]
    source: str

    @property
    def cf_model(self) -> str:
        return self.attrs.get("carFollowModel", "Krauss")

    def num(self, key: str, default: float) -> float:
        try:
            return float(self.attrs.get(key, default))
        except ValueError:
            return default


@dataclass(frozen=True)
class DemandItem:
    kind: str  # vehicle | flow | trip
    id: str
    vtype: str  # a vType or vTypeDistribution id
    ptype: str | None  # its own platoonctl.type param
    edges: tuple[str, ...]  # route edges, or (from, *via, to) of a trip/flow without route
    routed: bool  # edges are a full route (False: from/via/to, completed through the net)
    depart: str = "0"
    #: vehicles it inserts (a flow's expected number, from number / vehsPerHour / period /
    #: probability over [begin, end]; 1 for a vehicle or trip): the demand's shares
    count: float = 1.0


@dataclass(frozen=True)
class Road:
    """The chain of single-lane edges the demand drives on, front = the chain's end."""

    edges: tuple[str, ...]
    offsets: dict[str, float]  # edge / internal edge id -> distance of its start [m]
    length_m: float
    speeds: dict[str, float] = field(default_factory=dict)  # edge -> its lane's limit [m/s]
    #: multi-lane corridors only (None: one single-lane road): lane id (normal and internal
    #: lanes) -> lane key.  Lanes joined by the net's connections are one lane of the
    #: corridor (one key), so a lane added or dropped on either side (on-ramp, off-ramp,
    #: widening) keeps the other lanes' keys; a vehicle's key changes only when it changes
    #: lane.  Main-line lanes are numbered from the left on the first main edge they
    #: appear on (0, 1, ...), lanes only on ramps from RAMP_KEY_STRIDE.
    lane_keys: dict[str, int] | None = None

    @property
    def multi_lane(self) -> bool:
        return self.lane_keys is not None

    @property
    def main_lanes(self) -> int:
        """Most lanes of a main-line edge (1 on a single-lane road)."""
        if self.lane_keys is None:
            return 1
        return len({k for k in self.lane_keys.values() if k < RAMP_KEY_STRIDE})


#: lane keys of a ramp's lanes start at a multiple of this (main-line keys stay below it)
RAMP_KEY_STRIDE = 100


@dataclass(frozen=True)
class Scenario:
    cfg: Path
    net: Path
    routes: tuple[Path, ...]
    additional: tuple[Path, ...]
    step_length_s: float
    end_s: float | None
    seed: int | None  # <random_number><seed> of the cfg
    ballistic: bool
    vtypes: dict[str, VType]
    distributions: dict[str, tuple[str, ...]]
    demand: tuple[DemandItem, ...]
    road: Road
    meta: dict = field(default_factory=dict)  # scenario.json next to the cfg, if any
    warnings: tuple[str, ...] = ()  # legal but suspicious input (e.g. a flow of no vehicle)

    def members(self, vtype_or_dist: str) -> tuple[str, ...]:
        """The concrete vType ids behind a vehicle's ``type`` (a distribution's members)."""
        return self.distributions.get(vtype_or_dist, (vtype_or_dist,))

    def used_vtypes(self) -> dict[str, bool]:
        """vType id -> some vehicle of it has no own platoonctl.type param (needs a mapping)."""
        out: dict[str, bool] = {}
        for d in self.demand:
            for vt in self.members(d.vtype):
                out[vt] = out.get(vt, False) or d.ptype is None
        return out

    @property
    def vehicle_params(self) -> bool:
        """Does any demand element carry its own platoonctl.type param?"""
        return any(d.ptype is not None for d in self.demand)


# ------------------------------------------------------------------------------ vTypes


def _params(el: ET.Element) -> dict[str, str]:
    return {p.get("key", ""): p.get("value", "") for p in el.findall("param")}


def _raw_vtype(el: ET.Element) -> tuple[dict[str, str], dict[str, str]]:
    attrs = {k: v for k, v in el.attrib.items() if k != "id"}
    for child in el:
        if child.tag.startswith("carFollowing-"):
            attrs.setdefault("carFollowModel", child.tag[len("carFollowing-"):])
            for k, v in child.attrib.items():
                attrs.setdefault(k, v)
    return attrs, _params(el)


def _roots(files: list[Path], roots: dict[Path, ET.Element] | None) -> list[ET.Element]:
    """Each file's root element, parsed once (``roots`` keeps the ones parsed already)."""
    if roots is None:
        roots = {}
    for f in files:
        if f not in roots:
            roots[f] = parse_xml(f).getroot()
    return [roots[f] for f in files]


def _read_vtypes(files: list[Path], roots: dict[Path, ET.Element] | None = None,
                 ) -> tuple[dict[str, VType], dict[str, tuple[str, ...]]]:
    raw: dict[str, tuple[dict[str, str], dict[str, str], str]] = {}
    dists: dict[str, tuple[str, ...]] = {}
    for f, root in zip(files, _roots(files, roots), strict=True):
        for el in root.iter("vType"):
            vid = el.get("id")
            if vid:
                attrs, params = _raw_vtype(el)
                raw[vid] = (attrs, params, f.name)
        for d in root.iter("vTypeDistribution"):
            members = [v.get("id", "") for v in d.findall("vType")]
            members += (d.get("vTypes") or "").split()
            if d.get("id"):
                dists[d.get("id", "")] = tuple(m for m in members if m)

    def resolved(vid: str, seen: tuple[str, ...] = ()) -> tuple[dict[str, str], dict[str, str]]:
        attrs, params, _src = raw[vid]
        ref = attrs.get("refId")
        if ref is None:
            return attrs, params
        if ref not in raw or ref in seen:
            raise ScenarioError(f"vType {vid!r}: refId {ref!r} is not a vType of the scenario")
        base_a, base_p = resolved(ref, (*seen, vid))
        a = {**base_a, **{k: v for k, v in attrs.items() if k != "refId"}}
        return a, {**base_p, **params}

    out = {}
    for vid, (_a, _p, src) in raw.items():
        a, p = resolved(vid)
        out[vid] = VType(vid, a, p, src)
    return out, dists


# ------------------------------------------------------------------------------ demand


#: departures that wait for a person or container plan (SUMO's depart="triggered" forms)
TRIGGERED = ("triggered", "containerTriggered")


def _num(text: str | None) -> float | None:
    try:
        return float(text) if text is not None else None
    except ValueError:  # a time as h:m:s, a distribution: SUMO checks it
        return None


def flow_without_vehicles(el: ET.Element) -> str | None:
    """Why a ``<flow>`` yields no vehicle at all (as SUMO counts them), else None."""
    number = _num(el.get("number"))
    if el.get("number") is not None:
        return f'number="{el.get("number")}"' if number is not None and number <= 0 else None
    for key in ("vehsPerHour", "period", "probability"):
        v = _num(el.get(key))
        if v is not None and v <= 0 and key != "period":
            return f'{key}="{el.get(key)}"'
    begin, end = _num(el.get("begin") or "0"), _num(el.get("end"))
    if begin is not None and end is not None and end <= begin:
        return f'begin="{el.get("begin")}" = end="{el.get("end")}"' if end == begin else \
            f'end="{el.get("end")}" before begin="{el.get("begin")}"'
    return None


def flow_count(el: ET.Element, horizon_s: float = 3600.0) -> float:
    """Expected number of vehicles of a ``<flow>`` (``horizon_s``: its span without ``end``)."""
    number = _num(el.get("number"))
    if number is not None:
        return max(number, 0.0)
    begin = _num(el.get("begin") or "0") or 0.0
    end = _num(el.get("end"))
    span = max((end if end is not None else begin + horizon_s) - begin, 0.0)
    for key in ("vehsPerHour", "perHour"):
        v = _num(el.get(key))
        if v is not None:
            return span * v / 3600.0
    period = el.get("period") or ""
    if period.startswith("exp(") and period.endswith(")"):
        rate = _num(period[4:-1])
        return span * rate if rate is not None else 1.0
    if (v := _num(period)) is not None and v > 0:
        return span / v
    if (v := _num(el.get("probability"))) is not None:
        return span * v  # one chance per second
    return 1.0


def check_demand_element(f: Path, el: ET.Element, has_plans: bool) -> None:
    """What SUMO would accept but can never work: a platoonctl.type param that names no type,
    a triggered departure without any person/container plan in the route files."""
    from platoonctl.core.types import TYPE_NAMES

    own = _params(el).get(TYPE_PARAM)
    if own is not None and own.strip().upper() not in TYPE_NAMES:
        raise ScenarioError(f"{f}: {el.tag} {el.get('id')!r}: param {TYPE_PARAM}={own!r} is not "
                            f"{', '.join(TYPE_NAMES[:-1])} or {TYPE_NAMES[-1]}")
    dep = el.get("depart") or ""
    if dep in TRIGGERED and not has_plans:
        who = "person" if dep == "triggered" else "container"
        raise ScenarioError(f"{f}: {el.tag} {el.get('id')!r}: depart=\"{dep}\" waits for a "
                            f"{who} to board, and the route files hold no <{who}>: it would "
                            "never depart (give a departure time)")


def _read_demand(files: list[Path], empty: list[str] | None = None,
                 roots: dict[Path, ET.Element] | None = None) -> tuple[DemandItem, ...]:
    """The demand elements; ``empty`` collects the flows that yield no vehicle (left out)."""
    routes: dict[str, tuple[str, ...]] = {}
    items: list[DemandItem] = []
    trees = list(zip(files, _roots(files, roots), strict=True))
    has_plans = any(r.find(t) is not None for _, r in trees for t in ("person", "container",
                                                                    "personFlow"))
    for f, root in trees:
        for r in root.iter("route"):
            if r.get("id") and r.get("edges") is not None:
                routes[r.get("id", "")] = tuple(r.get("edges", "").split())
        for rd in root.iter("routeDistribution"):
            first = rd.find("route")
            if rd.get("id") and first is not None:  # one member stands for all (same road)
                routes.setdefault(rd.get("id", ""), tuple(
                    first.get("edges", "").split() or routes.get(first.get("refId", ""), ())))
        for el in root:
            if el.tag not in ("vehicle", "flow", "trip"):
                continue
            check_demand_element(f, el, has_plans)
            why = flow_without_vehicles(el) if el.tag == "flow" else None
            if why is not None:
                if empty is not None:
                    empty.append(f"flow {el.get('id')!r} ({why})")
                continue
            inner = el.find("route")
            ptype = _params(el).get(TYPE_PARAM)
            if inner is not None and inner.get("edges"):
                edges, routed = tuple(inner.get("edges", "").split()), True
            elif el.get("route"):
                rid = el.get("route", "")
                if rid not in routes:
                    raise ScenarioError(f"{f}: {el.tag} {el.get('id')!r}: route {rid!r} not found")
                edges, routed = routes[rid], True
            elif el.get("from") and el.get("to"):
                edges = (el.get("from", ""), *(el.get("via") or "").split(), el.get("to", ""))
                routed = False
            else:
                raise ScenarioError(f"{f}: {el.tag} {el.get('id')!r}: needs a route or from/to "
                                    "edges (junction-based demand is not supported)")
            items.append(DemandItem(el.tag, el.get("id", ""), el.get("type") or DEFAULT_VTYPE,
                                    ptype, edges, routed, el.get("depart") or el.get("begin")
                                    or "0", flow_count(el) if el.tag == "flow" else 1.0))
    return tuple(items)


# ------------------------------------------------------------------------------ net / road


@dataclass(frozen=True)
class _Net:
    lanes: dict[str, int]  # edge -> number of lanes (normal edges)
    length: dict[str, float]  # edge (normal and internal) -> length of its first lane [m]
    n_lanes: dict[str, int]  # edge (normal and internal) -> number of lanes
    #: (from lane, to lane, via lane or "") of every connection between lanes
    lane_links: list[tuple[str, str, str]]
    via: dict[tuple[str, str], list[str]]  # (from, to) -> internal edges between them
    succ: dict[str, set[str]]
    speed: dict[str, float] = field(default_factory=dict)  # edge -> its first lane's limit


def _read_net(path: Path) -> _Net:
    root = parse_xml(path).getroot()
    lanes: dict[str, int] = {}
    length: dict[str, float] = {}
    n_lanes: dict[str, int] = {}
    speed: dict[str, float] = {}
    for e in root.iter("edge"):
        eid = e.get("id", "")
        ls = e.findall("lane")
        if ls:
            length[eid] = float(ls[0].get("length", "0"))
            n_lanes[eid] = len(ls)
            speed[eid] = float(ls[0].get("speed", "13.89"))
        if e.get("function") != "internal":
            lanes[eid] = len(ls)
    lane_edge = {}
    for e in root.iter("edge"):
        for ln in e.findall("lane"):
            lane_edge[ln.get("id", "")] = e.get("id", "")
    via: dict[tuple[str, str], list[str]] = {}
    succ: dict[str, set[str]] = {}
    internal_next: dict[str, str] = {}
    links: list[tuple[str, str, str]] = []
    for c in root.iter("connection"):
        frm, to = c.get("from", ""), c.get("to", "")
        links.append((f"{frm}_{c.get('fromLane', '0')}", f"{to}_{c.get('toLane', '0')}",
                      c.get("via", "")))
        if frm.startswith(":"):
            if to.startswith(":"):
                internal_next[frm] = to
            continue
        succ.setdefault(frm, set()).add(to)
        chain: list[str] = []
        v = c.get("via")
        if v:
            ie = lane_edge.get(v, v.rsplit("_", 1)[0])
            while ie and ie not in chain:
                chain.append(ie)
                ie = internal_next.get(ie, "")
        via.setdefault((frm, to), chain)
    return _Net(lanes, length, n_lanes, links, via, succ, speed)


def _complete(items: tuple[DemandItem, ...], net: _Net) -> list[tuple[str, ...]]:
    """Edge sequences of the demand; trips' from/via/to completed along the net's unique
    successors (a single-lane road has no choice to make)."""
    seqs = []
    for d in items:
        for e in d.edges:
            if e not in net.lanes:
                raise ScenarioError(f"{d.kind} {d.id!r}: edge {e!r} is not in the net")
        if d.routed:
            seqs.append(d.edges)
            continue
        path = [d.edges[0]]
        for target in d.edges[1:]:
            while path[-1] != target:
                nxt = sorted(net.succ.get(path[-1], ()))
                if len(nxt) != 1 or len(path) > len(net.lanes):
                    raise ScenarioError(
                        f"{d.kind} {d.id!r}: no unique single-lane path from {path[-1]!r} to "
                        f"{target!r} (give it a route)")
                path.append(nxt[0])
        seqs.append(tuple(path))
    return seqs


def _chain_offsets(net: _Net,
                   edges: list[str] | tuple[str, ...]) -> tuple[dict[str, float], float]:
    """Start position of every edge of ``edges`` and of the internal edges between them,
    driving them in order, and the length of the whole chain [m]."""
    offsets: dict[str, float] = {}
    x = 0.0
    for k, e in enumerate(edges):
        offsets[e] = x
        x += net.length.get(e, 0.0)
        if k + 1 < len(edges):
            for ie in net.via.get((e, edges[k + 1]), []):
                offsets[ie] = x
                x += net.length.get(ie, 0.0)
    return offsets, x


def build_road(items: tuple[DemandItem, ...], net: _Net) -> Road:
    seqs = _complete(items, net)
    used = sorted({e for s in seqs for e in s})
    if any(net.lanes.get(e, 1) > 1 for e in used):
        return build_corridor(seqs, net)
    for e in used:
        if net.lanes.get(e, 1) != 1:
            raise ScenarioError(f"edge {e!r} has {net.lanes[e]} lanes: platoonctl drives "
                                "single-lane roads only")
    nxt: dict[str, str] = {}
    prv: dict[str, str] = {}
    for s in seqs:
        for a, b in zip(s, s[1:], strict=False):
            if (a, b) not in net.via and b not in net.succ.get(a, ()):
                raise ScenarioError(f"route edges {a!r} -> {b!r}: no connection in the net")
            if nxt.setdefault(a, b) != b or prv.setdefault(b, a) != a:
                raise ScenarioError(f"the routes do not form one road: edge {a!r} or {b!r} "
                                    "branches (platoonctl drives one single-lane road)")
    starts = [e for e in used if e not in prv]
    if len(starts) != 1:
        raise ScenarioError(f"the routes do not form one road ({len(starts)} separate pieces or "
                            "a ring; platoonctl drives one single-lane road)")
    order = [starts[0]]
    while order[-1] in nxt and len(order) <= len(used):
        order.append(nxt[order[-1]])
    offsets, x = _chain_offsets(net, order)
    return Road(tuple(order), offsets, x, {e: net.speed[e] for e in order if e in net.speed})


def _lane_keys(main: tuple[str, ...], used: set[str], net: _Net) -> dict[str, int]:
    """Lane id -> lane key (``Road.lane_keys``): lanes joined by connections (and their via
    lanes) are one corridor lane.  A lane that leads to several lanes (a diverge) is joined
    to the one on its own line only (main to main), so an off-ramp is a lane of its own."""
    parent: dict[str, str] = {}

    def find(u: str) -> str:
        while parent.setdefault(u, u) != u:
            parent[u] = parent[parent[u]]
            u = parent[u]
        return u

    def edge(lane: str) -> str:
        return lane.rsplit("_", 1)[0]

    on_main = set(main)
    succ: dict[str, list[tuple[str, str]]] = {}
    for frm, to, via in net.lane_links:
        if edge(frm).startswith(":") or edge(frm) not in used or edge(to) not in used:
            continue
        succ.setdefault(frm, []).append((to, via))
    for frm, outs in succ.items():
        keep = outs[0]
        if len(outs) > 1:  # a diverge: stay on the line the lane is on
            same = [o for o in outs if (edge(o[0]) in on_main) == (edge(frm) in on_main)]
            keep = (same or outs)[0]
        for to, via in outs:
            if (to, via) == keep:
                parent[find(frm)] = find(to)
            if via:  # a junction lane belongs to the lane it leads to
                parent[find(via)] = find(to)
    comps: dict[str, int] = {}
    n_main = 0
    for e in main:  # main-line lanes from the left, edge by edge
        for i in reversed(range(net.n_lanes.get(e, 1))):
            r = find(f"{e}_{i}")
            if r not in comps:
                comps[r] = n_main
                n_main += 1
    n_ramp = 0
    keys: dict[str, int] = {}
    for e in sorted(used) + sorted({ie for (a, b), v in net.via.items() if a in used
                                    and b in used for ie in v}):
        for i in reversed(range(net.n_lanes.get(e, 1))):
            r = find(f"{e}_{i}")
            if r not in comps:
                comps[r] = RAMP_KEY_STRIDE + n_ramp
                n_ramp += 1
            keys[f"{e}_{i}"] = comps[r]
    return keys


def build_corridor(seqs: list[tuple[str, ...]], net: _Net) -> Road:
    """A multi-lane corridor: the longest route is the main line (offsets along it as on a
    single-lane road); an edge off it gets the offset that puts its end at the start of the
    main edge it merges into (on-ramp) or its start at the end of the main edge it leaves
    (off-ramp).  Lane keys: see ``Road.lane_keys``."""
    for s in seqs:
        for a, b in zip(s, s[1:], strict=False):
            if (a, b) not in net.via and b not in net.succ.get(a, ()):
                raise ScenarioError(f"route edges {a!r} -> {b!r}: no connection in the net")
    main = max(seqs, key=lambda s: (sum(net.length.get(e, 0.0) for e in s), s))
    if len(set(main)) != len(main):
        raise ScenarioError(f"route {' '.join(main)!r} visits an edge twice (a ring; "
                            "platoonctl drives one corridor)")
    offsets, x = _chain_offsets(net, main)
    for s in seqs:
        for _ in range(len(s)):  # propagate from the main line outwards, both directions
            grew = False
            for k, e in enumerate(s):
                if e in offsets:
                    continue
                nxt = s[k + 1] if k + 1 < len(s) else None
                prv = s[k - 1] if k > 0 else None
                via_n = net.via.get((e, nxt), []) if nxt else []
                via_p = net.via.get((prv, e), []) if prv else []
                if nxt is not None and nxt in offsets:  # merges into a known edge
                    end = offsets[nxt] - sum(net.length.get(ie, 0.0) for ie in via_n)
                    offsets[e] = end - net.length.get(e, 0.0)
                elif prv is not None and prv in offsets:  # leaves a known edge
                    offsets[e] = (offsets[prv] + net.length.get(prv, 0.0)
                                  + sum(net.length.get(ie, 0.0) for ie in via_p))
                else:
                    continue
                grew = True
            if not grew:
                break
        if any(e not in offsets for e in s):
            raise ScenarioError(f"route {' '.join(s)!r}: does not touch the main line "
                                f"{' '.join(main)!r} (platoonctl drives one corridor)")
        for a, b in zip(s, s[1:], strict=False):  # junction lanes: from the edge they leave
            y = offsets[a] + net.length.get(a, 0.0)
            for ie in net.via.get((a, b), []):
                offsets.setdefault(ie, y)
                y += net.length.get(ie, 0.0)
    keys = _lane_keys(main, {e for s in seqs for e in s}, net)
    return Road(tuple(main), offsets, x,
                {e: net.speed[e] for e in main if e in net.speed}, lane_keys=keys)


# ------------------------------------------------------------------------------ scenario


def find_cfg(path: Path | str) -> Path:
    cfg = Path(path)
    if cfg.is_dir():
        cands = sorted(cfg.glob("*.sumocfg"))
        if len(cands) != 1:
            raise ScenarioError(f"{cfg}: expected exactly one .sumocfg in the folder")
        cfg = cands[0]
    if not cfg.is_file():
        raise ScenarioError(f"{cfg}: scenario file not found")
    return cfg


def read_scenario(path: Path | str) -> Scenario:
    """Read and check a scenario; ScenarioError (one line) on the first problem."""
    cfg = find_cfg(path)
    root = parse_xml(cfg).getroot()
    nets = _cfg_files(cfg, root, "net-file")
    if len(nets) != 1:
        raise ScenarioError(f"{cfg}: needs exactly one <net-file>, found {len(nets)}")
    routes = _cfg_files(cfg, root, "route-files")
    adds = _cfg_files(cfg, root, "additional-files")
    for f in [*nets, *routes, *adds]:
        if not f.is_file():
            raise ScenarioError(f"{cfg}: referenced file {f} not found")

    def _value(key: str) -> str | None:
        el = next(iter(root.iter(key)), None)
        return None if el is None else el.get("value")

    def _time(key: str, default: float | None) -> float | None:
        v = _value(key)
        if v is None:
            return default
        try:
            return float(v)
        except ValueError:
            raise ScenarioError(f"{cfg}: <{key}> is not a number: {v!r}") from None

    step = _time("step-length", 1.0) or 1.0
    end = _time("end", None)
    seed_txt = _value("seed")
    seed = int(seed_txt) if seed_txt and seed_txt.isdigit() else None
    bal = str(_value("step-method.ballistic") or "").lower() in ("true", "1", "yes")
    net = _read_net(nets[0])
    roots: dict[Path, ET.Element] = {}  # each route/additional file parsed once
    vtypes, dists = _read_vtypes([*adds, *routes], roots)
    empty: list[str] = []
    demand = _read_demand([*adds, *routes], empty, roots)
    if not demand and empty:  # the same rule as an empty route file
        raise ScenarioError(f"{cfg}: the route files yield no vehicle (as an empty route "
                            f"file): {', '.join(empty)}")
    if not demand:
        raise ScenarioError(f"{cfg}: the route files hold no <vehicle>, <flow> or <trip>")
    for d in demand:
        for vt in dists.get(d.vtype, (d.vtype,)):
            if vt not in vtypes and vt != DEFAULT_VTYPE:
                raise ScenarioError(f"{d.kind} {d.id!r}: vType {vt!r} is not defined")
    if any(vt == DEFAULT_VTYPE for d in demand for vt in dists.get(d.vtype, (d.vtype,))):
        vtypes.setdefault(DEFAULT_VTYPE, VType(DEFAULT_VTYPE, {}, {}, "SUMO default"))
    road = build_road(demand, net)
    meta_path = cfg.parent / "scenario.json"
    try:
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{meta_path}: malformed JSON ({exc})") from None
    warnings = tuple(f"{e} yields no vehicle: left out" for e in empty)
    return Scenario(cfg.resolve(), nets[0], tuple(routes), tuple(adds), float(step), end, seed,
                    bal, vtypes, dists, demand, road, meta, warnings)


def vehicle_ids_known(sc: Scenario, vid: str) -> bool:
    """Can a vehicle with this id ever depart? (a <vehicle>/<trip> id or ``<flow id>.<n>``)"""
    for d in sc.demand:
        if d.kind == "flow":
            head, _, n = vid.rpartition(".")
            if head == d.id and n.isdigit():
                return True
        elif d.id == vid:
            return True
    return False
