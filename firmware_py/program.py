"""The weld program file (TOML): parsing and validation into frozen dataclasses.

``load_program(path)`` / ``parse_program(text_or_dict)`` return a
:class:`Program`. Units are in the key names (mm, s, deg, A, V, m/min,
Hz). Unknown keys, wrong types and out-of-range values raise
``UserError`` naming the key path (``weave.amplitude_mm: must be in (0, 20],
got -3``; array items as ``seam[0].points[2].pos_mm[1]``). The schema is in
docs/program.md. Reachability is not checked here (pre-flight does it);
``RobotSpec.build()`` builds the arm lazily from its data.

Loading is total and bounded (docs/program.md, "Validation limits"): any
file content gives a ``Program`` or one ``UserError`` line, never another
exception; file size, nesting, counts and every value that reaches a CAN
signal are checked, and a program whose pre-flight would simulate more than
``MAX_PASS_TICKS`` ticks for a pass (or ``MAX_PROGRAM_TICKS`` in all) is
refused naming the key that makes it long.
"""
from __future__ import annotations

import codecs
import math
import os
import re
import stat
import sys
import tomllib
from collections import Counter
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from canbus.errors import UserError
from firmware_py.pattern.multipass import ORDERS, BeadPass, Fillet, VGroove, plan_fillet, plan_v_groove
from firmware_py.pattern.checks import (WIRE_FEED_MIN_M_MIN, as_bool, as_float, as_floats, as_int, as_name, as_str,
                                        as_vector, in_range, shown, shown_key, signal_range)
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.sinlut import MathTrig
from firmware_py.pattern.waveforms import build_shape
from firmware_py.pattern.seam import Seam, TeachPoint, TrapezoidMove
from firmware_py.pattern.stitch import (CORNER_ZONE_MAX_MM, REMAINDER_MODES, ArcLossPolicy, ArcSettings, CraterSettings,
                                        MotionSettings, StitchLayout, StitchSection, StitchSequencer, StitchSpan,
                                        continuous, layout_stitches, validate_sections, validate_travel_speed)

GROOVES = ("v", "fillet")
V_REQUIRED = ("angle_deg", "root_gap_mm", "bead_width_mm", "layer_height_mm", "overlap", "layers")
ARC_OVERRIDE_KEYS = ("current_a", "voltage_v", "wire_feed_m_min")
FEED_HOLD_MODES = ("arc_off", "hold_arc")

# Limits of the file and of the work it may ask for (docs/program.md, "Validation limits").
PROGRAM_MAX_BYTES = 1 << 20          # 1 MiB: hundreds of seams; read at most this much
NESTING_MAX = 32                     # arrays / inline tables inside each other (the schema needs 5)
PASSES_MAX = 1000                    # runs along seams in a program (so also seams)
OVERRIDES_MAX = 500                  # [[multipass.pass]] tables of one groove
STITCHES_MAX = 10_000                # stitches along one seam
MAX_PASS_TICKS = 3_600_000           # 1 h at 1 kHz: the ticks pre-flight may simulate for one pass
MAX_PROGRAM_TICKS = 4 * MAX_PASS_TICKS   # and for the whole program: a bound on pre-flight's time
# An arm without a closed-form IK has pre-flight solve the general 6R IK at every tick, 17-50 times
# the cost of a closed-form tick (docs/kinematics.md; the upper figure on this loaded VM): its caps
# are this much smaller.
GENERAL_IK_TICK_WEIGHT = 50
LINK_MAX_M = 10.0                    # DH a, d: larger than any industrial arm
ANGLE_MAX_DEG = 360.0                # DH twists and offsets, tool RPY


# ---- generic readers ------------------------------------------------------------------

def _table(path: str, value: Any, known: tuple[str, ...]) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise UserError(f"{path or 'program'}: must be a table, got {type(value).__name__} {shown(value)}")
    for key in value:
        if key not in known:
            raise UserError(f"{_join(path, shown_key(str(key)))}: unknown key (known: {', '.join(sorted(known))})")
    return value


def _array(path: str, value: Any, limit: int, what: str) -> list[Any]:
    """``value`` as an array of at most ``limit`` entries."""
    if not isinstance(value, list):
        raise UserError(f"{path}: must be an array of {what}, got {type(value).__name__} {shown(value)}")
    if len(value) > limit:
        raise UserError(f"{path}: {len(value)} {what}, above the {limit} a program may have")
    return value


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _dataclass_kwargs(path: str, table: Mapping[str, Any], cls: type, ints: tuple[str, ...] = (),
                      strs: tuple[str, ...] = (), skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """Typed keyword arguments for ``cls`` from a table whose keys are ``cls``'s field names."""
    known = tuple(f.name for f in fields(cls)) + skip
    _table(path, table, known)
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key in skip:
            continue
        q = _join(path, key)
        out[key] = as_int(q, value) if key in ints else as_str(q, value) if key in strs else as_float(q, value)
    return out


# ---- robot ----------------------------------------------------------------------------

@dataclass(frozen=True)
class DHTable:
    """``[robot.dh]``: standard DH (metres, degrees); θ_i = θ_offset_i + sign_i·q_i."""

    a_m: tuple[float, ...]
    d_m: tuple[float, ...]
    alpha_deg: tuple[float, ...]
    theta_offset_deg: tuple[float, ...] = (0.0,) * 6
    joint_sign: tuple[float, ...] = (1.0,) * 6
    limits_deg: tuple[tuple[float, float], ...] | None = None


@dataclass(frozen=True)
class RobotSpec:
    """``[robot]``: a built-in arm name or a DH table, the tool (TCP) pose, a home position."""

    builtin: str | None = "ninh2022"
    dh: DHTable | None = None
    tcp_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tcp_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home_deg: tuple[float, ...] | None = None

    def tool_transform(self) -> np.ndarray:
        """T_flange_tcp (4, 4, metres)."""
        from firmware_py.transforms import pose_mm_deg

        return pose_mm_deg(self.tcp_mm, self.tcp_rpy_deg)

    def home_rad(self) -> np.ndarray:
        """The home joint vector (6,) rad: ``home_deg``, or all zero."""
        return np.radians(self.home_deg) if self.home_deg is not None else np.zeros(6)

    def build(self):
        """The :class:`firmware_py.kinematics.DHRobot` with this tool (imported lazily)."""
        from firmware_py.kinematics import DHRobot, builtin_robot

        if self.builtin is not None:
            return builtin_robot(self.builtin).with_tool(self.tool_transform())
        dh = self.dh
        assert dh is not None
        return DHRobot(a=dh.a_m, d=dh.d_m, alpha=np.radians(dh.alpha_deg),
                       theta_offset=np.radians(dh.theta_offset_deg), joint_sign=dh.joint_sign,
                       limits=None if dh.limits_deg is None else np.radians(dh.limits_deg),
                       tool=self.tool_transform(), name="program")


def _read_robot(value: Any) -> RobotSpec:
    t = _table("robot", value, ("builtin", "dh", "tool", "home_deg"))
    if ("builtin" in t) == ("dh" in t):
        raise UserError("robot: give exactly one of robot.builtin and a [robot.dh] table")
    builtin = as_str("robot.builtin", t["builtin"]) if "builtin" in t else None
    if builtin is not None:
        from firmware_py.kinematics import BUILTIN_ROBOTS

        if builtin not in BUILTIN_ROBOTS:
            raise UserError(f"robot.builtin: unknown arm {builtin!r}, choose one of {', '.join(BUILTIN_ROBOTS)}")
    dh = _read_dh(t["dh"]) if "dh" in t else None
    tool = _table("robot.tool", t.get("tool", {}), ("tcp_mm", "tcp_rpy_deg"))
    tcp_mm = as_vector("robot.tool.tcp_mm", tool["tcp_mm"]) if "tcp_mm" in tool else (0.0, 0.0, 0.0)
    tcp_rpy = as_vector("robot.tool.tcp_rpy_deg", tool["tcp_rpy_deg"]) if "tcp_rpy_deg" in tool else (0.0, 0.0, 0.0)
    for i, v in enumerate(tcp_mm):
        in_range("robot.tool", f"tcp_mm[{i}]", v, -1000.0, 1000.0)
    for i, v in enumerate(tcp_rpy):
        in_range("robot.tool", f"tcp_rpy_deg[{i}]", v, -ANGLE_MAX_DEG, ANGLE_MAX_DEG)
    home = as_floats("robot.home_deg", t["home_deg"], 6) if "home_deg" in t else None
    return RobotSpec(builtin, dh, tcp_mm, tcp_rpy, home)


def _read_dh(value: Any) -> DHTable:
    p = "robot.dh"
    t = _table(p, value, tuple(f.name for f in fields(DHTable)))
    for key in ("a_m", "d_m", "alpha_deg"):
        if key not in t:
            raise UserError(f"{p}.{key}: required (6 numbers)")
    kw: dict[str, Any] = {k: as_floats(f"{p}.{k}", t[k], 6) for k in t if k != "limits_deg"}
    for i, s in enumerate(kw.get("joint_sign", ())):
        if s not in (1.0, -1.0):
            raise UserError(f"{p}.joint_sign[{i}]: must be 1 or -1, got {s:g}")
    for key, bound in (("a_m", LINK_MAX_M), ("d_m", LINK_MAX_M), ("alpha_deg", ANGLE_MAX_DEG),
                       ("theta_offset_deg", ANGLE_MAX_DEG)):
        for i, v in enumerate(kw.get(key, ())):
            in_range(p, f"{key}[{i}]", v, -bound, bound)
    if "limits_deg" in t:
        rows = t["limits_deg"]
        if not isinstance(rows, list) or len(rows) != 6:
            raise UserError(f"{p}.limits_deg: must be 6 pairs [min, max], got {shown(rows)}")
        pairs = tuple(as_floats(f"{p}.limits_deg[{i}]", r, 2) for i, r in enumerate(rows))
        bound = _setpoint_max_deg()
        for i, (lo, hi) in enumerate(pairs):
            if not lo < hi:
                raise UserError(f"{p}.limits_deg[{i}]: min must be below max, got [{lo:g}, {hi:g}]")
            for value in (lo, hi):
                in_range(p, f"limits_deg[{i}]", value, -bound, bound, note=" deg (the JointSetpoints range)")
        kw["limits_deg"] = pairs
    return DHTable(**kw)


def _setpoint_max_deg() -> float:
    """The largest |joint position| every JointSetpoints SP_J signal carries (the DBC), floored to 0.001 deg."""
    ranges = [signal_range("JointSetpoints", f"SP_J{j}") for j in range(1, 7)]
    limit_rad = min(min(-low, high) for low, high, _ in ranges)
    return math.floor(math.degrees(limit_rad) * 1000.0) / 1000.0


# ---- stitch / multipass ---------------------------------------------------------------

@dataclass(frozen=True)
class StitchSpec:
    """``[stitch]``: sections (None: a continuous seam) and the weave-phase option."""

    sections: tuple[StitchSection, ...] | None = None
    weave_phase_continuous: bool = False
    remainder: str = "weld"         # the shortened last stitch: weld | skip | error (layout_stitches)

    def layout(self, seam_length_mm: float, prefix: str = "stitch") -> StitchLayout:
        """The stitch layout; refuses, before laying it out, one of more than ``STITCHES_MAX`` stitches."""
        sections = self.sections or continuous(seam_length_mm)
        fixed = sum(sec.count or 0 for sec in sections)
        last = sections[-1]
        fill = 0 if last.count is not None else math.ceil(seam_length_mm / last.pitch_mm) + 1
        if fixed + fill > STITCHES_MAX:
            path = f"{prefix}.section[{len(sections) - 1}]" if len(sections) > 1 else prefix
            raise UserError(f"{path}.pitch_mm: {last.length_mm:g} mm stitches every {last.pitch_mm:g} mm make "
                            f"about {fixed + fill} stitches along the {seam_length_mm:g} mm seam, above the "
                            f"{STITCHES_MAX} a seam may have; raise {path}.pitch_mm")
        return layout_stitches(seam_length_mm, sections, prefix, self.remainder)


def _read_section(path: str, value: Any) -> StitchSection:
    t = _table(path, value, ("length_mm", "pitch_mm", "gap_mm", "count"))
    if "length_mm" not in t:
        raise UserError(f"{path}.length_mm: required")
    length = as_float(f"{path}.length_mm", t["length_mm"])
    if ("pitch_mm" in t) == ("gap_mm" in t):
        raise UserError(f"{path}: give exactly one of pitch_mm (start to start) and gap_mm (end to start)")
    pitch = (as_float(f"{path}.pitch_mm", t["pitch_mm"]) if "pitch_mm" in t
             else length + as_float(f"{path}.gap_mm", t["gap_mm"]))
    count = as_int(f"{path}.count", t["count"]) if "count" in t else None
    return StitchSection(length, pitch, count)


def _read_stitch(path: str, value: Any) -> StitchSpec:
    t = _table(path, value, ("length_mm", "pitch_mm", "gap_mm", "count", "section", "weave_phase_continuous",
                             "remainder"))
    cont = as_bool(f"{path}.weave_phase_continuous", t["weave_phase_continuous"]) if "weave_phase_continuous" in t else False
    remainder = as_str(f"{path}.remainder", t.get("remainder", "weld"))
    if remainder not in REMAINDER_MODES:
        raise UserError(f"{path}.remainder: must be one of {'|'.join(REMAINDER_MODES)}, got {shown(remainder)}")
    single = {k: v for k, v in t.items() if k in ("length_mm", "pitch_mm", "gap_mm", "count")}
    if "section" in t:
        if single:
            raise UserError(f"{path}: give either length_mm/pitch_mm or [[{path}.section]] tables, not both")
        rows = _array(f"{path}.section", t["section"], STITCHES_MAX, "tables")
        if not rows:
            raise UserError(f"{path}.section: must be a non-empty array of tables")
        sections = tuple(_read_section(f"{path}.section[{i}]", r) for i, r in enumerate(rows))
    elif single:
        sections = (_read_section(path, single),)
    else:
        return StitchSpec(None, cont, remainder)
    validate_sections(sections, path)
    return StitchSpec(sections, cont, remainder)


@dataclass(frozen=True)
class PassOverride:
    """``[[multipass.pass]]``: settings for one layer (index None) or one bead."""

    layer: int
    index: int | None = None
    weave: Mapping[str, Any] | None = None
    travel_speed_mm_s: float | None = None
    current_a: float | None = None
    voltage_v: float | None = None
    wire_feed_m_min: float | None = None

    def matches(self, bead: BeadPass) -> bool:
        return self.layer == bead.layer and self.index in (None, bead.index)


@dataclass(frozen=True)
class MultipassSpec:
    """``[multipass]``: the groove, pass order, interpass wait and per-pass overrides."""

    groove: VGroove | Fillet
    order: str = "left_to_right"
    interpass_wait_s: float = 0.0
    overrides: tuple[PassOverride, ...] = ()
    key: str = "multipass"          # its table's key path, for messages (``seam[1].multipass``)

    def passes(self) -> tuple[BeadPass, ...]:
        if isinstance(self.groove, VGroove):
            return plan_v_groove(self.groove, self.order)
        return plan_fillet(self.groove, self.order)


def _read_multipass(path: str, value: Any) -> MultipassSpec:
    common = ("groove", "order", "interpass_wait_s", "pass")
    t = _table(path, value, common + tuple(f.name for f in fields(VGroove)) + tuple(f.name for f in fields(Fillet)))
    groove = as_str(f"{path}.groove", t.get("groove", "v"))
    if groove not in GROOVES:
        raise UserError(f"{path}.groove: must be one of {'|'.join(GROOVES)}, got {shown(groove)}")
    body = {k: v for k, v in t.items() if k not in common}
    label = lambda f: f"{path}.{f}"  # noqa: E731 - the key-path namer of the groove checks
    if groove == "v":
        kw = _dataclass_kwargs(path, body, VGroove, ints=("layers",), skip=("measured_widths_mm",))
        if "measured_widths_mm" in body:
            kw["measured_widths_mm"] = as_floats(f"{path}.measured_widths_mm", body["measured_widths_mm"])
        for key in V_REQUIRED:
            if key not in kw:
                raise UserError(f"{path}.{key}: required for groove = \"v\"")
        spec: VGroove | Fillet = VGroove(**kw)
    else:
        kw = _dataclass_kwargs(path, body, Fillet, ints=("layers",), strs=("wall_side",))
        for key in ("leg_mm", "layers"):
            if key not in kw:
                raise UserError(f"{path}.{key}: required for groove = \"fillet\"")
        spec = Fillet(**kw)
    spec.validate(label)
    order = as_str(f"{path}.order", t.get("order", "left_to_right"))
    if order not in ORDERS:
        raise UserError(f"{path}.order: must be one of {'|'.join(ORDERS)}, got {shown(order)}")
    wait = as_float(f"{path}.interpass_wait_s", t.get("interpass_wait_s", 0.0))
    in_range(path, "interpass_wait_s", wait, 0.0, 3600.0)
    rows = _array(f"{path}.pass", t.get("pass", []), OVERRIDES_MAX, "tables")
    overrides = tuple(_read_override(f"{path}.pass[{i}]", r) for i, r in enumerate(rows))
    return MultipassSpec(spec, order, wait, overrides, path)


def _read_override(path: str, value: Any) -> PassOverride:
    t = _table(path, value, tuple(f.name for f in fields(PassOverride)))
    if "layer" not in t:
        raise UserError(f"{path}.layer: required")
    kw: dict[str, Any] = {"layer": as_int(f"{path}.layer", t["layer"])}
    in_range(path, "layer", kw["layer"], 1, 50)
    if "index" in t:
        kw["index"] = as_int(f"{path}.index", t["index"])
        in_range(path, "index", kw["index"], 1, 100)
    if "weave" in t:
        kw["weave"] = dict(_table(f"{path}.weave", t["weave"], tuple(f.name for f in fields(WeaveParams))))
    for key in ("travel_speed_mm_s",) + ARC_OVERRIDE_KEYS:
        if key in t:
            kw[key] = as_float(f"{path}.{key}", t[key])
    if "travel_speed_mm_s" in kw:
        validate_travel_speed(path, kw["travel_speed_mm_s"])
    ArcSettings(**{k: kw[k] for k in ARC_OVERRIDE_KEYS if k in kw}).validate(path)   # the given ones; defaults pass
    return PassOverride(**kw)


# ---- program --------------------------------------------------------------------------

@dataclass(frozen=True)
class SeamSpec:
    """One ``[[seam]]``: teach points and its effective (merged) settings."""

    name: str
    points: tuple[TeachPoint, ...]
    weave_table: Mapping[str, Any]
    weave: WeaveParams
    travel_speed_mm_s: float
    stitch: StitchSpec
    multipass: MultipassSpec | None
    speed_key: str = "motion.travel_speed_mm_s"     # where travel_speed_mm_s comes from, for messages
    stitch_key: str = "stitch"                      # and the stitch table
    corner_zone_mm: float = MotionSettings.corner_zone_mm     # the [motion] zone, for points without zone_mm

    def geometry(self) -> Seam:
        return Seam(self.points, corner_zone_mm=self.corner_zone_mm)


@dataclass(frozen=True)
class PassSettings:
    """Resolved settings of one run along a seam (one bead, or the single pass)."""

    bead: BeadPass
    weave: WeaveParams
    arc: ArcSettings
    travel_speed_mm_s: float


@dataclass(frozen=True)
class ConsoleSettings:
    """``[console]``: what the operator's feed hold (``!``) does to the arc (docs/console.md).

    ``feed_hold = "arc_off"``: travel stops, crater fill in place, arc off;
    resume re-ignites ``arc.loss.overlap_mm`` back. ``"hold_arc"``: travel
    stops with the arc on for at most ``feed_hold_max_s``, then as arc_off.
    """

    feed_hold: str = "arc_off"
    feed_hold_max_s: float = 2.0

    def validate(self, prefix: str = "console") -> None:
        if self.feed_hold not in FEED_HOLD_MODES:
            raise UserError(f"{prefix}.feed_hold: must be one of {'|'.join(FEED_HOLD_MODES)}, "
                            f"got {shown(self.feed_hold)}")
        in_range(prefix, "feed_hold_max_s", self.feed_hold_max_s, 0.0, 30.0)


@dataclass(frozen=True)
class Program:
    name: str
    robot: RobotSpec
    motion: MotionSettings
    arc: ArcSettings
    crater: CraterSettings
    arc_loss: ArcLossPolicy
    seams: tuple[SeamSpec, ...]
    console: ConsoleSettings = ConsoleSettings()

    def passes(self, seam_index: int) -> tuple[PassSettings, ...]:
        """Every run along seam ``seam_index`` in execution order, overrides applied.

        Without ``[multipass]`` one run with offset (0, 0) (layer 1, index 1).
        """
        seam = self.seams[seam_index]
        beads = seam.multipass.passes() if seam.multipass else (BeadPass(1, 1, 0.0, 0.0),)
        out = []
        for bead in beads:
            weave_table = dict(seam.weave_table)
            arc, speed = self.arc, seam.travel_speed_mm_s
            for ov in (seam.multipass.overrides if seam.multipass else ()):
                if ov.matches(bead):
                    weave_table.update(ov.weave or {})
                    speed = ov.travel_speed_mm_s or speed
                    arc = replace(arc, **{k: getattr(ov, k) for k in ARC_OVERRIDE_KEYS if getattr(ov, k) is not None})
            out.append(PassSettings(bead, WeaveParams.from_mapping(weave_table), arc, speed))
        return tuple(out)


TOP_KEYS = ("name", "robot", "motion", "seam", "weave", "arc", "stitch", "multipass", "console")
SEAM_KEYS = ("name", "points", "weave", "stitch", "multipass", "travel_speed_mm_s")


def load_program(path: str | Path) -> Program:
    """Read and validate a program file: a regular file of at most 1 MiB of UTF-8 TOML."""
    p = Path(path)
    return parse_program(_read_text(p), source=_printable(str(p)))


def parse_program(source_text: str | Mapping[str, Any], source: str = "program") -> Program:
    """Validate a program given as TOML text or an already parsed mapping."""
    if isinstance(source_text, str):
        doc: Mapping[str, Any] = _parse_toml(source_text, source)
    else:
        doc = source_text
    _table("", doc, TOP_KEYS)
    name = as_name("name", doc["name"]) if "name" in doc else (_printable(Path(source).stem)[:64] or "program")
    robot = _read_robot(doc.get("robot", {"builtin": "ninh2022"}))
    motion = MotionSettings(**_dataclass_kwargs("motion", doc.get("motion", {}), MotionSettings, ints=("tick_hz",)))
    motion.validate()
    arc_t = _table("arc", doc.get("arc", {}), tuple(f.name for f in fields(ArcSettings)) + ("crater", "loss"))
    arc = ArcSettings(**_dataclass_kwargs("arc", arc_t, ArcSettings, ints=("ignition_retries",), skip=("crater", "loss")))
    arc.validate()
    crater = CraterSettings(**_dataclass_kwargs("arc.crater", arc_t.get("crater", {}), CraterSettings, strs=("mode",)))
    crater.validate()
    loss = ArcLossPolicy(**_dataclass_kwargs("arc.loss", arc_t.get("loss", {}), ArcLossPolicy,
                                             ints=("max_restarts",), strs=("mode",)))
    loss.validate()
    weave_table = dict(_table("weave", doc.get("weave", {}), tuple(f.name for f in fields(WeaveParams))))
    _validated_weave(weave_table, "weave", motion, motion.travel_speed_mm_s)
    stitch = _read_stitch("stitch", doc.get("stitch", {}))
    multipass = _read_multipass("multipass", doc["multipass"]) if "multipass" in doc else None
    rows = _array("seam", doc.get("seam"), PASSES_MAX, "[[seam]] tables") if "seam" in doc else None
    if not rows:
        raise UserError("seam: at least one [[seam]] table with points is required")
    seams = tuple(_read_seam(i, r, weave_table, motion, stitch, multipass) for i, r in enumerate(rows))
    console = ConsoleSettings(**_dataclass_kwargs("console", doc.get("console", {}), ConsoleSettings,
                                                  strs=("feed_hold",)))
    console.validate()
    program = Program(name, robot, motion, arc, crater, loss, seams, console)
    passes = 0
    seam_ticks: dict[int, float] = {}           # estimated pre-flight ticks by seam
    caps = _TickCaps.of(robot)
    for i, seam in enumerate(seams):
        if seam.multipass:
            beads = seam.multipass.passes()
            passes += len(beads)
            if passes > PASSES_MAX:
                raise UserError(f"{seam.multipass.key}: the program's seams need more than {PASSES_MAX} passes "
                                f"(seam[{i}] {len(beads)}); fewer layers or wider beads")
            for k, ov in enumerate(seam.multipass.overrides):
                if not any(ov.matches(b) for b in beads):
                    raise UserError(f"seam[{i}]: multipass.pass[{k}] (layer {ov.layer}, index {ov.index}) "
                                    f"matches no bead of the {beads[-1].layer}-layer plan")
        else:
            passes += 1
        spans = seam.stitch.layout(seam.geometry().length_mm, f"seam[{i}].stitch").spans
        runs = program.passes(i)
        moves = SeamMoves.of(spans, crater, motion)
        for speed in sorted({run.travel_speed_mm_s for run in runs}):     # the ramp-down length at each speed
            StitchSequencer(spans, arc, crater, replace(motion, travel_speed_mm_s=speed), loss)
        for k, run in enumerate(runs):
            run.weave.validate(motion.tick_s, run.travel_speed_mm_s, f"seam[{i}].pass[{k}].weave")
            keys = _setting_keys(seam, run.bead)
            _check_crater_wire_feed(run.arc, crater, keys)
            seam_ticks[i] = seam_ticks.get(i, 0.0) + _pass_ticks(program, i, k, run, moves, keys, caps)
            _check_program_ticks(program, seam_ticks, caps)     # at once: the work of this loop stays bounded too
    return program


# ---- the file -------------------------------------------------------------------------

def _printable(text: str) -> str:
    """``text`` as is when it prints on one line, else quoted and cut (a path in a message)."""
    return text if text.isprintable() else shown(text)


def _read_text(p: Path) -> str:
    """The text of a regular file of at most ``PROGRAM_MAX_BYTES`` of UTF-8 (a UTF-8 byte-order mark is skipped)."""
    label = _printable(str(p))
    try:
        # O_NONBLOCK: a FIFO opens at once instead of waiting for a writer (reads of regular files ignore it).
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError as exc:
        raise UserError(f"{label}: cannot read program file ({exc.strerror})") from None
    except ValueError:                  # a NUL character in the path
        raise UserError(f"{label}: cannot read program file (a NUL character in the path)") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise UserError(f"{label}: not a regular file ({_file_kind(info.st_mode)}); a program is a TOML file")
        if info.st_size > PROGRAM_MAX_BYTES:
            raise UserError(f"{label}: {info.st_size} bytes, above the {PROGRAM_MAX_BYTES} (1 MiB) a program may have")
        chunks, size = [], 0
        while size <= PROGRAM_MAX_BYTES:
            chunk = os.read(fd, PROGRAM_MAX_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise UserError(f"{label}: cannot read program file ({exc.strerror})") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > PROGRAM_MAX_BYTES:      # grew since fstat (or a size the kernel does not report, as in /proc)
        raise UserError(f"{label}: more than the {PROGRAM_MAX_BYTES} bytes (1 MiB) a program may have")
    return _decode(label, data)


def _file_kind(mode: int) -> str:
    for test, kind in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a file"


def _decode(label: str, data: bytes) -> str:
    """UTF-8 text of ``data``; other encodings are named with the offset and line of the first bad byte."""
    for bom, encoding in ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
                          (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16")):
        if data.startswith(bom):
            raise UserError(f"{label}: {encoding} text (byte-order mark {bom.hex(' ').upper()}); "
                            f"save the program as UTF-8")
    start = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    nul = data.find(b"\0", start)
    try:
        text = data[start:nul if nul >= 0 else len(data)].decode("utf-8")
    except UnicodeDecodeError as exc:
        offset = start + exc.start
        raise UserError(f"{label}: not UTF-8: byte 0x{data[offset]:02X} at offset {offset} "
                        f"({_where(data, offset)}); save the program as UTF-8") from None
    if nul >= 0:
        raise UserError(f"{label}: a NUL byte at offset {nul} ({_where(data, nul)}): binary data, or UTF-16/32 "
                        f"without a byte-order mark; save the program as UTF-8")
    return text


def _where(data: bytes | str, offset: int) -> str:
    newline = b"\n" if isinstance(data, bytes) else "\n"
    line_start = data.rfind(newline, 0, offset) + 1
    return f"line {data.count(newline, 0, offset) + 1}, column {offset - line_start + 1}"


# Strings and comments (whose brackets do not nest) and the brackets that do: enough of TOML's
# lexer to bound the nesting before tomllib recurses into it.
_NESTING_TOKENS = re.compile(r'"""(?:[^"\\]|\\.|"(?!""))*"""'         # multi-line basic string
                             r"|'''.*?'''"                            # multi-line literal string
                             r'|"(?:[^"\\\n]|\\.)*"'                  # basic string
                             r"|'[^'\n]*'"                            # literal string
                             r"|#[^\n]*"                              # comment
                             r"|[\[\]{}]", re.DOTALL)


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    depth = 0
    for token in _NESTING_TOKENS.finditer(text):
        c = token.group()
        if c == "[" or c == "{":
            depth += 1
            if depth > NESTING_MAX:
                raise UserError(f"{source}: arrays and inline tables nested more than {NESTING_MAX} deep "
                                f"({_where(text, token.start())})")
        elif c == "]" or c == "}":
            depth = max(0, depth - 1)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{source}: not valid TOML ({_one_line(str(exc))})") from None
    except RecursionError:              # the scan above should have caught it
        raise UserError(f"{source}: arrays and inline tables nested too deep") from None
    except ValueError as exc:           # int(): more digits than sys.get_int_max_str_digits()
        raise UserError(f"{source}: {_long_integer(text) or _one_line(str(exc))}") from None


def _one_line(text: str) -> str:
    line = " ".join(text.split())
    return line if len(line) <= 200 else line[:200] + "..."


def _long_integer(text: str) -> str | None:
    """Where ``text`` has an integer with more digits than Python converts, with its key."""
    limit = sys.get_int_max_str_digits()
    for match in re.finditer(r"[0-9][0-9_]{%d,}" % (limit - 1), text):
        digits = sum(ch.isdigit() for ch in match.group())
        if digits <= limit:
            continue
        line_start = text.rfind("\n", 0, match.start()) + 1
        key = re.search(r"([A-Za-z0-9_.\-\"\' ]+?)\s*=\s*[+-]?$", text[line_start:match.start()])
        name = shown_key(key.group(1).strip()) if key else "a value"
        return (f"{_where(text, match.start())}: {name} is an integer of {digits} digits, "
                f"more than the {limit} Python reads")
    return None


# ---- checks across settings ------------------------------------------------------------

def _setting_keys(seam: SeamSpec, bead: BeadPass) -> dict[str, str]:
    """The key path each overridable setting of ``bead``'s run comes from (as :meth:`Program.passes` applies them)."""
    keys = {"travel_speed_mm_s": seam.speed_key, **{k: f"arc.{k}" for k in ARC_OVERRIDE_KEYS}}
    for k, ov in enumerate(seam.multipass.overrides if seam.multipass else ()):
        if ov.matches(bead):
            for name in keys:
                if getattr(ov, name) is not None:
                    keys[name] = f"{seam.multipass.key}.pass[{k}].{name}"
    return keys


def _check_crater_wire_feed(arc: ArcSettings, crater: CraterSettings, keys: Mapping[str, str]) -> None:
    """The derived crater wire feed (no ``arc.crater.wire_feed_m_min``) must fit ArcCmd_CraterWireFeed."""
    if crater.wire_feed_m_min is not None:
        return
    wire_feed = crater.crater_wire_feed_m_min(arc)
    _, high, scale = signal_range("ArcCommand", "ArcCmd_CraterWireFeed")
    sent = round(wire_feed / scale) * scale           # what the controller encodes
    if WIRE_FEED_MIN_M_MIN <= wire_feed and sent <= high:
        return
    current, feed = keys["current_a"], keys["wire_feed_m_min"]
    formula = (f"{feed} {arc.wire_feed_m_min:g} m/min x arc.crater.current_a {crater.current_a:g} A / "
               f"{current} {arc.current_a:g} A")
    if sent > high:
        raise UserError(f"{current}: {arc.current_a:g} A gives a crater wire feed of {wire_feed:.3g} m/min "
                        f"({formula}), above the {high:g} m/min the power source takes (ArcCmd_CraterWireFeed); "
                        f"raise {current}, lower arc.crater.current_a or {feed}, or set arc.crater.wire_feed_m_min")
    raise UserError(f"{current}: {arc.current_a:g} A gives a crater wire feed of {wire_feed:.3g} m/min ({formula}), "
                    f"below the {WIRE_FEED_MIN_M_MIN:g} m/min minimum wire feed; lower {current}, raise "
                    f"arc.crater.current_a or {feed}, or set arc.crater.wire_feed_m_min")


@dataclass(frozen=True)
class SeamMoves:
    """The carrier moves of a seam's stitch layout, as {distance (mm, to 1e-9 mm): how many}.

    The same for every pass along the seam (only the speeds differ), and
    stitches repeat: a pass's estimate plans each distinct move once.
    """

    stitches: int
    weld_mm: Mapping[float, int]          # each stitch
    back_step_mm: Mapping[float, int]     # each back-step crater (none in the other modes)
    air_mm: Mapping[float, int]           # from each stitch end (back-step included) to the next start; lifts

    @classmethod
    def of(cls, spans: tuple[StitchSpan, ...], crater: CraterSettings, motion: MotionSettings) -> "SeamMoves":
        back_mm = crater.back_step_mm if crater.mode == "back_step" else 0.0
        air = [abs(nxt.start_mm - prev.end_mm) + back_mm for prev, nxt in zip(spans, spans[1:])]
        lifts = [motion.approach_lift_mm] * 2 if motion.approach_lift_mm > 0.0 else []
        back = [min(back_mm, span.length_mm) for span in spans] if back_mm else []
        return cls(len(spans), _counts(span.length_mm for span in spans), _counts(back), _counts(air + lifts))


def _counts(distances_mm) -> dict[float, int]:
    # 1e-9 mm: float noise of the layout, far below a tick's travel.
    return dict(Counter(round(d, 9) for d in distances_mm))


def pass_time_parts(program: Program, seam_index: int, run: PassSettings, moves: SeamMoves,
                    keys: Mapping[str, str]) -> list[tuple[float, str, str]]:
    """Upper estimate of the emulated time of one run's sequence, as (seconds, key, what) parts.

    What pre-flight simulates tick by tick: approach, per stitch preflow,
    ignition (counted at its timeout), weld, crater, burnback and the air
    move to the next stitch, postflow, depart. Every move is counted as the
    rest-to-rest :class:`TrapezoidMove` the sequencer plans (at most that
    long); robot-stop weave dwells stop the carrier for their ticks plus a
    feed ramp of v/a each.
    """
    motion, arc, crater = program.motion, run.arc, program.crater
    v, a, v_air, dt = run.travel_speed_mm_s, motion.accel_mm_s2, motion.air_speed_mm_s, motion.tick_s
    v_back = crater.back_step_speed_mm_s or v

    def timed(counts: Mapping[float, int], speed_mm_s: float) -> tuple[float, float, float]:
        """(mm, s at full speed, s more for the ramps) of rest-to-rest moves."""
        total_mm = sum(d * n for d, n in counts.items())
        total_s = sum(n * TrapezoidMove.plan(d, speed_mm_s, a).duration_s for d, n in counts.items())
        return total_mm, total_mm / speed_mm_s, max(0.0, total_s - total_mm / speed_mm_s)

    weld_mm, weld_s, weld_ramps_s = timed(moves.weld_mm, v)
    back_mm, back_s, back_ramps_s = timed(moves.back_step_mm, v_back)
    air_mm, air_s, air_ramps_s = timed(moves.air_mm, v_air)
    n = moves.stitches
    per_stitch_s = arc.preflow_s + arc.ignition_timeout_s + crater.time_s + arc.burnback_s + 8 * dt
    parts = [(weld_s, keys["travel_speed_mm_s"], f"{weld_mm:g} mm of weld at {v:g} mm/s"),
             (back_s, "arc.crater.back_step_speed_mm_s", f"{back_mm:g} mm of back-steps at {v_back:g} mm/s"),
             (air_s, "motion.air_speed_mm_s", f"{air_mm:g} mm of air moves at {v_air:g} mm/s"),
             (weld_ramps_s + back_ramps_s + air_ramps_s, "motion.accel_mm_s2", f"the speed ramps at {a:g} mm/s^2"),
             (n * per_stitch_s, program.seams[seam_index].stitch_key,
              f"{n} stitches with {per_stitch_s:g} s of preflow, ignition, crater and burnback each"),
             (arc.postflow_s, "arc.postflow_s", "the postflow")]
    weave = run.weave
    if weave.enabled and weave.dwell_mode == "robot_stop":
        omega = 2.0 * math.pi * weave.nominal_frequency_hz(v)
        points = [pt for pt in build_shape(weave, MathTrig(), omega, dt).dwell_points if pt.ticks]
        cycles = weld_mm / (weave.pitch_mm or v / float(weave.frequency_hz))
        dwell_s = sum(pt.ticks for pt in points) * dt + len(points) * v / a
        parts.append((cycles * dwell_s, f"seam[{seam_index}].weave.dwell_mode",
                      f"{cycles:.0f} weave cycles with {dwell_s:g} s of robot_stop dwell each"))
    return parts


@dataclass(frozen=True)
class _TickCaps:
    """The pre-flight ticks a pass and a program may take with this arm, and why (for messages)."""

    pass_ticks: int
    program_ticks: int
    note: str                       # why they are smaller than MAX_PASS_TICKS and MAX_PROGRAM_TICKS ("": not)

    @classmethod
    def of(cls, robot: RobotSpec) -> "_TickCaps":
        reason = robot.build().closed_form_reason
        if reason is None:
            return cls(MAX_PASS_TICKS, MAX_PROGRAM_TICKS, "")
        return cls(MAX_PASS_TICKS // GENERAL_IK_TICK_WEIGHT, MAX_PROGRAM_TICKS // GENERAL_IK_TICK_WEIGHT,
                   f"1/{GENERAL_IK_TICK_WEIGHT} of a closed-form arm's, as pre-flight solves the general IK at "
                   f"every tick of this arm: {reason}")


def _pass_ticks(program: Program, seam_index: int, k: int, run: PassSettings, moves: SeamMoves,
                keys: Mapping[str, str], caps: _TickCaps) -> float:
    """The run's estimated pre-flight ticks; refuses more than ``caps.pass_ticks`` naming the key that weighs most."""
    parts = pass_time_parts(program, seam_index, run, moves, keys)
    total_s = sum(seconds for seconds, _, _ in parts)
    ticks = total_s * program.motion.tick_hz
    if ticks > caps.pass_ticks:
        seconds, key, what = max(parts)
        raise UserError(f"{key}: seam[{seam_index}] pass {k + 1} (layer {run.bead.layer} bead {run.bead.index}) "
                        f"would last about {total_s:.0f} s ({ticks:.3g} ticks at {program.motion.tick_hz} Hz), "
                        f"above the {caps.pass_ticks:.3g} ticks a pass may take ({caps.note or '1 h at 1 kHz'}); "
                        f"{what} take {seconds:.0f} s of it")
    return ticks


def _check_program_ticks(program: Program, seam_ticks: Mapping[int, float], caps: _TickCaps) -> None:
    """The estimated pre-flight ticks of all passes so far (by seam) must stay within ``caps.program_ticks``."""
    total = sum(seam_ticks.values())
    if total <= caps.program_ticks:
        return
    seam, most = max(seam_ticks.items(), key=lambda item: item[1])
    hz = program.motion.tick_hz
    raise UserError(f"seam[{seam}]: the program's passes would last more than {total / hz:.0f} s ({total:.3g} ticks "
                    f"at {hz} Hz), above the {caps.program_ticks:.3g} ticks a program may take "
                    f"({caps.note or '4 h at 1 kHz'}); seam[{seam}] takes {most / hz:.0f} s of it")


def _validated_weave(table: Mapping[str, Any], prefix: str, motion: MotionSettings,
                     travel_speed_mm_s: float) -> WeaveParams:
    weave = WeaveParams.from_mapping(table, prefix)
    weave.validate(motion.tick_s, travel_speed_mm_s, prefix)
    return weave


def _read_seam(i: int, value: Any, weave_table: Mapping[str, Any], motion: MotionSettings,
               stitch: StitchSpec, multipass: MultipassSpec | None) -> SeamSpec:
    p = f"seam[{i}]"
    t = _table(p, value, SEAM_KEYS)
    name = as_name(f"{p}.name", t.get("name", f"seam{i + 1}"))
    if "points" not in t:
        raise UserError(f"{p}.points: required, an array of {{ pos_mm = [x, y, z], rpy_deg = [rx, ry, rz] }}")
    rows = _array(f"{p}.points", t["points"], PROGRAM_MAX_BYTES, "teach points")
    points = []
    for k, row in enumerate(rows):
        q = f"{p}.points[{k}]"
        pt = _table(q, row, ("pos_mm", "rpy_deg", "via_mm", "zone_mm"))
        for key in ("pos_mm", "rpy_deg"):
            if key not in pt:
                raise UserError(f"{q}.{key}: required (3 numbers)")
        pos, rpy = as_vector(f"{q}.pos_mm", pt["pos_mm"]), as_vector(f"{q}.rpy_deg", pt["rpy_deg"])
        via = as_vector(f"{q}.via_mm", pt["via_mm"]) if "via_mm" in pt else None
        for key, vector in (("pos_mm", pos), ("via_mm", via or ())):
            for axis, v in enumerate(vector):
                in_range(f"{q}", f"{key}[{axis}]", v, -5000.0, 5000.0)
        for axis, v in enumerate(rpy):
            in_range(f"{q}", f"rpy_deg[{axis}]", v, -360.0, 360.0)
        zone = as_float(f"{q}.zone_mm", pt["zone_mm"]) if "zone_mm" in pt else None
        if zone is not None:
            in_range(q, "zone_mm", zone, 0.0, CORNER_ZONE_MAX_MM)
        points.append(TeachPoint(pos, rpy, via, zone))
    Seam(points, p, motion.corner_zone_mm)
    merged = dict(weave_table)
    if "weave" in t:
        merged.update(_table(f"{p}.weave", t["weave"], tuple(f.name for f in fields(WeaveParams))))
    speed_key = f"{p}.travel_speed_mm_s" if "travel_speed_mm_s" in t else "motion.travel_speed_mm_s"
    speed = as_float(speed_key, t["travel_speed_mm_s"]) if "travel_speed_mm_s" in t else motion.travel_speed_mm_s
    validate_travel_speed(p, speed)
    weave = _validated_weave(merged, f"{p}.weave", motion, speed)
    seam_stitch = _read_stitch(f"{p}.stitch", t["stitch"]) if "stitch" in t else stitch
    seam_mp = _read_multipass(f"{p}.multipass", t["multipass"]) if "multipass" in t else multipass
    return SeamSpec(name, tuple(points), merged, weave, speed, seam_stitch, seam_mp, speed_key,
                    f"{p}.stitch" if "stitch" in t else "stitch", motion.corner_zone_mm)
