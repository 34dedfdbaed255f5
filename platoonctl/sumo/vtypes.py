"""platoonctl types of the user's vehicles, and the per-pattern vTypes derived from theirs.

Type of a vehicle (CAV/CHV/AV/HV), first match wins:
1. a ``platoonctl.type`` param on the vehicle (``<vehicle>``/``<flow>``/``<trip>``);
2. a ``platoonctl.type`` param on its vType;
3. ``--type-map``: ``VTYPE=TYPE`` entries, comma-separated, vType ids may be shell globs
   (``'car*=HV,cav=CAV'``), or ``@file`` (TOML or JSON: a table/object ``{"car*": "HV"}``,
   optionally under a ``type_map`` key); entries are tried in the order written;
4. ``--unmapped HV|AV``; with ``--unmapped error`` (default) an unresolved vType is an error.

Pattern vTypes (``derived_vtypes_xml``): for every user vType a CAV or CHV drives, one vType per
pattern of that type (SPEC §4), id ``<vType>.<PATTERN>`` (e.g. ``cav.PA``), written into the run
directory.  A copy of the user's vType in which only these change (``PATTERN_OVERRIDES``):

- ``carFollowModel`` and ``tau`` from the pattern (CACC PA 0.6 s / CA 1.0 s, ACC A 1.4 s, IDM
  PH 0.8 / CH 1.2 / H 1.8 s);
- CACC: ``tauCACCToACC`` = tau (the ACC fallback keeps the pattern's headway);
- IDM: ``delta`` and ``stepping`` kept when the user's model is IDM, else the SPEC's 4 / 0.25 s;
- the user's model-specific attributes (``MODEL_ATTRS``: ACC/CACC gains, Wiedemann, W99,
  EIDM, ... parameters) are dropped, so the pattern's model runs with SUMO's default gains;
- ``probability`` (a distribution weight) is dropped.

Everything else (length, minGap, accel, decel, emergencyDecel, apparentDecel, maxSpeed,
speedFactor, speedDev, sigma, actionStepLength, vClass, emissionClass, color, lc*/jm*, params)
is copied as written.  AV and HV vehicles are never switched: they keep the user's vType.
"""

from __future__ import annotations

import fnmatch
import json
from dataclasses import dataclass, field
from pathlib import Path

from platoonctl.core.models import ModelParams
from platoonctl.core.types import PATTERN_MODEL, Model, Pattern, VehicleType
from platoonctl.errors import PlatoonctlError as ConfigError
from platoonctl.errors import ScenarioError
from platoonctl.sumo.inputs import Scenario, VType
from platoonctl.xml_text import quoteattr

#: the patterns each vehicle type can take (SPEC §4)
TYPE_PATTERNS: dict[VehicleType, tuple[Pattern, ...]] = {
    VehicleType.CAV: (Pattern.PA, Pattern.CA, Pattern.A),
    VehicleType.CHV: (Pattern.PH, Pattern.CH, Pattern.H),
    VehicleType.AV: (Pattern.A,),
    VehicleType.HV: (Pattern.H,),
}
CONTROLLED = (VehicleType.CAV, VehicleType.CHV)
UNMAPPED_CHOICES = ("error", "HV", "AV")
_MODEL_NAME = {Model.IDM: "IDM", Model.ACC: "ACC", Model.CACC: "CACC"}
#: car-following models a pattern can replace (their generic attributes carry over)
DERIVABLE_MODELS = frozenset({
    "Krauss", "KraussOrig1", "KraussPS", "KraussX", "SKrauss", "SmartSK", "IDM", "IDMM", "EIDM",
    "ACC", "CACC", "Daniel1", "PWagner2009", "BKerner", "Wiedemann", "W99"})
#: attributes a pattern sets
PATTERN_OVERRIDES = ("carFollowModel", "tau", "tauCACCToACC", "delta", "stepping")
#: attributes that belong to the user's car-following model and are dropped
MODEL_ATTRS = frozenset({
    "tauCACCToACC", "delta", "stepping", "adaptTime", "adaptFactor", "tmp1", "tmp2", "tmp3",
    "tmp4", "tmp5", "tauLast", "apProb", "k", "phi", "security", "estimation",
    "speedControlGain", "speedControlMinGap", "gapClosingControlGainSpeed",
    "gapClosingControlGainSpace", "gapControlGainSpeed", "gapControlGainSpace",
    "collisionAvoidanceGainSpeed", "collisionAvoidanceGainSpace", "collisionAvoidanceOverride",
    "speedControlGainCACC", "gapClosingControlGainGap", "gapClosingControlGainGapDot",
    "gapControlGainGap", "gapControlGainGapDot", "collisionAvoidanceGainGap",
    "collisionAvoidanceGainGapDot", "collisionMinGapFactor", "applyDriverState", "trainType",
    "probability", "cc1", "cc2", "cc3", "cc4", "cc5", "cc6", "cc7", "cc8", "cc9",
    "maxvehpreview", "tauReactionTime", "tauActionStepLength", "sigmaleader", "sigmagap",
    "sigmaerror", "jerkmax", "epsilonacc", "taccmax", "Mflatness", "Mbegin", "coolness",
    "useVehDynamics", "refId"})


def derived_id(base: str, pattern: int) -> str:
    return f"{base}.{Pattern(pattern).name}"


def template_id(pattern: int) -> str:
    """The run's template vType of a pattern (its model and headway only): copied, with the
    generic attributes of the vehicle's vType, for vTypes created while the simulation runs."""
    return f"platoonctl.template.{Pattern(pattern).name}"


# ------------------------------------------------------------------------------ --type-map


@dataclass(frozen=True)
class TypeMap:
    """Ordered (vType glob, VehicleType) entries."""

    entries: tuple[tuple[str, VehicleType], ...] = ()
    source: str = ""

    @staticmethod
    def parse(text: str | None) -> TypeMap:
        if not text:
            return TypeMap()
        if text.startswith("@"):
            from platoonctl.resources import bundled_path

            # a bundled scenario's map by name (@flows_mixed/types.toml) when no such file here
            return TypeMap._from_file(bundled_path(text[1:]) or Path(text[1:]))
        pairs = []
        for part in text.split(","):
            part = part.strip()
            if not part:
                continue
            pat, eq, name = part.partition("=")
            if not eq or not pat.strip():
                raise ConfigError(f"type_map: entry {part!r} is not VTYPE=TYPE")
            pairs.append((pat.strip(), name.strip()))
        return TypeMap(tuple((p, _type_name(p, n)) for p, n in pairs), text)

    @staticmethod
    def _from_file(path: Path) -> TypeMap:
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise ConfigError(f"type_map: cannot read {path} ({exc.strerror or exc})") from None
        import tomllib  # only a TOML type map needs it (~2 ms at start-up)

        try:
            data = (tomllib.loads(raw.decode()) if path.suffix.lower() == ".toml"
                    else json.loads(raw.decode()))
        except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"type_map: {path}: malformed {path.suffix[1:] or 'JSON'} "
                              f"({str(exc).splitlines()[0]})") from None
        if isinstance(data, dict) and isinstance(data.get("type_map"), dict):
            data = data["type_map"]
        if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
            raise ConfigError(f"type_map: {path}: expected a table of VTYPE = \"TYPE\" entries")
        return TypeMap(tuple((str(k), _type_name(str(k), v)) for k, v in data.items()),
                       f"@{path}")

    def lookup(self, vtype: str) -> tuple[VehicleType, str] | None:
        for pat, t in self.entries:
            if fnmatch.fnmatchcase(vtype, pat):
                return t, pat
        return None

    def unused(self, vtypes: list[str]) -> list[str]:
        return [p for p, _t in self.entries if not any(fnmatch.fnmatchcase(v, p) for v in vtypes)]

    def shadowed(self, vtypes: list[str]) -> list[str]:
        """Warnings for entries that can never apply: a repeated pattern, or one whose every
        matching vType an earlier entry already takes (the first match wins)."""
        out = []
        for i, (pat, t) in enumerate(self.entries):
            earlier = self.entries[:i]
            same = next((e for e in earlier if e[0] == pat), None)
            if same is not None:
                verdict = "repeats" if same[1] == t else f"contradicts (first wins: {same[1].name})"
                out.append(f"--type-map entry '{pat}={t.name}' {verdict} the earlier "
                           f"'{same[0]}={same[1].name}': it is ignored")
                continue
            hit = [v for v in vtypes if fnmatch.fnmatchcase(v, pat)]
            if hit and all(any(fnmatch.fnmatchcase(v, p) for p, _ in earlier) for v in hit):
                out.append(f"--type-map entry '{pat}={t.name}' is shadowed: every vType it matches "
                           f"({', '.join(hit)}) is taken by an earlier entry (first match wins)")
        return out


def _type_name(pattern: str, name: str) -> VehicleType:
    try:
        return VehicleType[name.strip().upper()]
    except KeyError:
        raise ConfigError(f"type_map: unknown type {name!r} for {pattern!r} (use CAV, CHV, AV "
                          "or HV)") from None


# ------------------------------------------------------------------------------ resolution


@dataclass(frozen=True)
class TypeResolution:
    """Which platoonctl type each vType of the scenario stands for, and why."""

    vtype_class: dict[str, VehicleType]
    source: dict[str, str]  # vType -> "vType param" | "--type-map 'car*'" | "--unmapped HV"
    unmapped: str = "error"
    vehicle_params: bool = False  # some vehicles carry their own platoonctl.type
    warnings: tuple[str, ...] = ()
    #: (vType, its derived patterns) for every vType a CAV or CHV drives
    bases: tuple[tuple[str, tuple[int, ...]], ...] = field(default=())

    def of_vehicle(self, vid: str, vtype: str, own: str) -> int:
        """Type code of a vehicle from its own param (may be '') and its vType."""
        if own:
            try:
                return int(VehicleType[own.strip().upper()])
            except KeyError:
                raise ScenarioError(f"vehicle {vid!r}: param platoonctl.type={own!r} is not "
                                    "CAV, CHV, AV or HV") from None
        t = self.vtype_class.get(vtype)
        if t is None:
            if self.unmapped == "error":
                raise ScenarioError(f"vehicle {vid!r}: vType {vtype!r} has no platoonctl type "
                                    "(--type-map / --unmapped)")
            return int(VehicleType[self.unmapped])
        return int(t)

    def to_json(self) -> dict:
        return {vt: {"type": t.name, "from": self.source[vt]}
                for vt, t in sorted(self.vtype_class.items())}


def resolve_types(sc: Scenario, type_map: TypeMap, unmapped: str = "error") -> TypeResolution:
    if unmapped not in UNMAPPED_CHOICES:
        raise ConfigError(f"unmapped: must be one of {', '.join(UNMAPPED_CHOICES)}, got "
                          f"{unmapped!r}")
    used = sc.used_vtypes()
    cls: dict[str, VehicleType] = {}
    src: dict[str, str] = {}
    missing = []
    for vt in sorted(sc.vtypes):
        p = sc.vtypes[vt].params.get("platoonctl.type")
        if p is not None:
            try:
                cls[vt], src[vt] = VehicleType[p.strip().upper()], "vType param"
            except KeyError:
                raise ScenarioError(f"vType {vt!r}: param platoonctl.type={p!r} is not CAV, "
                                    "CHV, AV or HV") from None
            continue
        hit = type_map.lookup(vt)
        if hit is not None:
            cls[vt], src[vt] = hit[0], f"--type-map {hit[1]!r}"
        elif used.get(vt):
            if unmapped == "error":
                missing.append(vt)
            else:
                cls[vt], src[vt] = VehicleType[unmapped], f"--unmapped {unmapped}"
    if missing:
        raise ScenarioError(
            f"vTypes without a platoonctl type: {', '.join(missing)} (give --type-map "
            f"'{missing[0]}=HV,...' with CAV/CHV/AV/HV, a platoonctl.type param, or --unmapped "
            "HV|AV)")
    warnings = tuple(f"--type-map entry {p!r} matches no vType of the scenario"
                     for p in type_map.unused(sorted(sc.vtypes))) \
        + tuple(type_map.shadowed(sorted(sc.vtypes)))
    # bases of CAV/CHV vehicles: mapped vTypes of those classes and the vTypes of vehicles
    # whose own param says CAV/CHV
    classes: dict[str, set[VehicleType]] = {}
    for d in sc.demand:
        own = d.ptype.strip().upper() if d.ptype is not None else None
        for vt in sc.members(d.vtype):
            t = VehicleType[own] if own in VehicleType.__members__ else cls.get(vt)
            if t in CONTROLLED:
                classes.setdefault(vt, set()).add(t)
    bases = []
    for b in sorted(classes):
        model = sc.vtypes[b].cf_model
        if model not in DERIVABLE_MODELS:
            raise ScenarioError(f"vType {b!r}: carFollowModel {model!r} cannot be replaced by a "
                                "platoon pattern (map it to AV or HV, which keep their model)")
        pats = tuple(int(p) for t in CONTROLLED if t in classes[b] for p in TYPE_PATTERNS[t])
        for pat in pats:
            if derived_id(b, pat) in sc.vtypes:
                raise ScenarioError(f"vType id {derived_id(b, pat)!r} collides with a derived "
                                    "pattern vType: rename it")
        bases.append((b, pats))
    return TypeResolution(cls, src, unmapped, sc.vehicle_params, warnings, tuple(bases))


@dataclass(frozen=True)
class Catalog:
    """What the controller needs about the vehicles' vTypes at run time.

    vTypes the scenario's files do not map (created while the simulation runs, e.g. by
    ``vehicletype.copy``, SUMO's DEFAULT_VEHTYPE of a ``vehicle.add``) go through the same
    rules when their first vehicle appears: the vType's ``platoonctl.type`` param, the type map,
    ``unmapped``; ``runtime`` records them (summary ``types``, "from" ending in "(run time)")."""

    resolution: TypeResolution
    vtypes: dict[str, VType]
    type_map: TypeMap = field(default_factory=TypeMap)
    runtime: dict[str, tuple[VehicleType, str]] = field(default_factory=dict)

    @property
    def vehicle_params(self) -> bool:
        return self.resolution.vehicle_params

    def type_of(self, vid: str, vtype: str, own: str) -> int:
        return self.resolution.of_vehicle(vid, vtype, own)

    def knows(self, vtype: str) -> bool:
        """Did the scenario's files resolve this vType?"""
        return vtype in self.resolution.vtype_class

    def type_of_runtime(self, vid: str, vtype: str, param: str) -> int:
        """Type code of a vehicle without its own param whose vType the files do not map;
        ``param``: the vType's platoonctl.type param as SUMO holds it ('' = none)."""
        hit = self.runtime.get(vtype)
        if hit is None:
            if param:
                try:
                    hit = (VehicleType[param.strip().upper()], "vType param (run time)")
                except KeyError:
                    raise ScenarioError(f"vType {vtype!r}: param platoonctl.type={param!r} is "
                                        "not CAV, CHV, AV or HV") from None
            elif (m := self.type_map.lookup(vtype)) is not None:
                hit = (m[0], f"--type-map {m[1]!r} (run time)")
            elif self.resolution.unmapped != "error":
                u = self.resolution.unmapped
                hit = (VehicleType[u], f"--unmapped {u} (run time)")
            else:
                raise ScenarioError(
                    f"vehicle {vid!r}: vType {vtype!r} (not mapped by the scenario's files: "
                    f"created while the simulation runs?) has no platoonctl type (give "
                    f"--type-map '{vtype}=HV,...', a platoonctl.type param, or --unmapped HV|AV)")
            self.runtime[vtype] = hit
        return int(hit[0])

    def geometry(self, vtype: str) -> tuple[float, float, float]:
        """(length, minGap, tau) of a vType [m, m, s]; SUMO's passenger defaults if unset."""
        vt = self.vtypes.get(vtype)
        if vt is None:
            return 5.0, 2.5, 1.0
        return vt.num("length", 5.0), vt.num("minGap", 2.5), vt.num("tau", 1.0)

    def summary(self) -> dict:
        """Per vType: its platoonctl type, where it came from, its car-following model."""
        out = self.resolution.to_json()
        for vt, d in out.items():
            d["carFollowModel"] = self.vtypes[vt].cf_model if vt in self.vtypes else "?"
        for vt, (t, src) in sorted(self.runtime.items()):
            out[vt] = {"type": t.name, "from": src, "carFollowModel":
                       self.vtypes[vt].cf_model if vt in self.vtypes else "(run time)"}
        return out


# ------------------------------------------------------------------------------ derived file


def pattern_attrs(base: dict[str, str], pattern: int, params: ModelParams) -> dict[str, str]:
    """The derived vType's attributes (without id) for one pattern."""
    model = Model(PATTERN_MODEL[pattern])
    tau = params.headways_s[pattern]
    user_model = base.get("carFollowModel", "Krauss")
    out = {k: v for k, v in base.items() if k not in MODEL_ATTRS and k != "carFollowModel"
           and k != "tau"}
    out["carFollowModel"] = _MODEL_NAME[model]
    out["tau"] = f"{tau:g}"
    if model == Model.IDM:
        keep = user_model == "IDM"
        out["delta"] = base["delta"] if keep and "delta" in base else f"{params.idm.delta:g}"
        out["stepping"] = base["stepping"] if keep and "stepping" in base else "0.25"
    elif model == Model.CACC:
        out["tauCACCToACC"] = f"{tau:g}"
    return out


def derived_vtypes_xml(sc: Scenario, res: TypeResolution, params: ModelParams | None = None
                       ) -> str:
    """The additional file with every derived pattern vType (valid for ``sumo -X always``)."""
    p = params or ModelParams()
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             "<!-- generated by platoonctl run: per-pattern copies of the scenario's vTypes "
             "(see docs/sumo.md); the scenario's own files are not modified -->",
             '<additional xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
             'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/additional_file.xsd">']
    for b, pats in res.bases:
        vt = sc.vtypes[b]
        for pat in pats:
            attrs = pattern_attrs(vt.attrs, pat, p)
            a = " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items())
            kids = "".join(f"\n        <param key={quoteattr(k)} value={quoteattr(v)}/>"
                           for k, v in vt.params.items())
            lines.append(f"    <vType id={quoteattr(derived_id(b, pat))} {a}"
                         + (f">{kids}\n    </vType>" if kids else "/>"))
    # templates for vTypes created while the simulation runs (TraCI cannot set a model)
    for pat in Pattern:
        attrs = pattern_attrs({}, int(pat), p)
        a = " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items())
        lines.append(f"    <vType id={quoteattr(template_id(int(pat)))} {a}/>")
    lines.append("</additional>")
    return "\n".join(lines) + "\n"
