"""Multi-pass planning: bead offsets for V-grooves and fillets (docs/multipass.md).

Pure functions. Offsets are in the groove frame of :mod:`firmware_py.pattern.seam`:
x along the seam (travel), y across (+y = left of travel = +W of the weave
frame), z up from the root (opposite the taught torch approach). Lengths in
mm, angles in degrees. In a cross-section drawn with x out of the page, +y
is to the right, so "left to right" in a drawing means ascending y: this is
the order the report's pseudo-code generates ("start position: left side").

Layers count from 1 at the root; pass ``index`` counts from 1 within a layer
in execution order. ``work_angle_deg`` is a rotation of the torch about the
groove x axis (right-hand rule) relative to the taught torch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from canbus.errors import UserError
from firmware_py.pattern.checks import at_least, shown
from firmware_py.pattern.seam import Seam
from firmware_py.transforms import rotx

Array = NDArray[np.float64]
Label = Callable[[str], str]

ORDERS = ("left_to_right", "right_to_left", "alternating", "outside_in")
WALL_SIDES = ("left", "right")
COUNT_TOL = 1e-9            # (W - w)/step within this of an integer counts as that integer
LAYERS_MAX = 50
BEADS_MAX = 100             # per layer
# Sanity minimums (docs/program.md, "Validation limits"): a bead narrower than 1 mm or a layer
# thinner than 0.5 mm is a typo; at 1e-9 mm the bead count of a layer alone would not fit in memory.
BEAD_WIDTH_MIN_MM = 1.0
LAYER_HEIGHT_MIN_MM = 0.5
LEG_MIN_MM = 1.0


@dataclass(frozen=True)
class BeadPass:
    """One bead: layer (1 = root), index in execution order within the layer."""

    layer: int
    index: int
    y_mm: float
    z_mm: float
    work_angle_deg: float = 0.0


@dataclass(frozen=True)
class VGroove:
    """Symmetric V-groove: included angle, root gap, bead and layer size.

    ``shrink_per_layer`` narrows the width of layer n by (1 - k)^(n-1)
    (transverse shrinkage predicted per completed layer); ``measured_widths_mm``
    replaces the computed width of the first len(...) layers (touch sensing or
    laser measurement), after which the prediction resumes.
    """

    angle_deg: float
    root_gap_mm: float
    bead_width_mm: float
    layer_height_mm: float
    overlap: float
    layers: int
    shrink_per_layer: float = 0.0
    measured_widths_mm: tuple[float, ...] = ()

    def validate(self, label: Label = lambda f: f"multipass.{f}") -> None:
        """Raise ``UserError`` naming the field (``label(field)``), the value and the limit."""
        _check(label("angle_deg"), self.angle_deg, 0.0, 150.0, lo_open=False, hi_open=True)
        _check(label("root_gap_mm"), self.root_gap_mm, 0.0, 30.0)
        _check(label("bead_width_mm"), self.bead_width_mm, 0.0, 50.0, lo_open=True)
        at_least(label("bead_width_mm"), self.bead_width_mm, BEAD_WIDTH_MIN_MM, "mm")
        _check(label("layer_height_mm"), self.layer_height_mm, 0.0, 20.0, lo_open=True)
        at_least(label("layer_height_mm"), self.layer_height_mm, LAYER_HEIGHT_MIN_MM, "mm")
        _check(label("overlap"), self.overlap, 0.0, 1.0, hi_open=True)
        _check(label("layers"), self.layers, 1, LAYERS_MAX)
        _check(label("shrink_per_layer"), self.shrink_per_layer, 0.0, 0.5)
        for i, width in enumerate(self.measured_widths_mm):
            _check(label(f"measured_widths_mm[{i}]"), width, 0.0, 200.0, lo_open=True)
        if self.angle_deg == 0.0 and self.root_gap_mm == 0.0:
            raise UserError(f"{label('root_gap_mm')}: a 0 deg groove needs a root gap > 0, got 0")
        for layer in range(1, self.layers + 1):     # the plan's bead count, before any bead is laid out
            width = layer_width_mm(self, layer)
            beads = pass_count(width, self.bead_width_mm, self.overlap)
            if beads > BEADS_MAX:
                raise UserError(f"{label('bead_width_mm')}: {self.bead_width_mm:g} mm beads at overlap "
                                f"{self.overlap:g} need {beads} beads for the {width:g} mm width of layer "
                                f"{layer}, above {BEADS_MAX}; raise {label('bead_width_mm')}, lower "
                                f"{label('overlap')} or {label('layers')}")


@dataclass(frozen=True)
class Fillet:
    """Fillet weld between a floor and a wall at 90 deg.

    ``leg_mm`` is the floor leg, ``leg2_mm`` the wall leg (None: equal legs).
    ``layers`` layers with 1, 2, 3, ... beads (docs/multipass.md).
    ``wall_side``: the wall is on the +y ("left") or -y ("right") side of
    the groove frame. ``work_angle_spread_deg``: total spread of the torch
    work angle across a layer with many beads.
    """

    leg_mm: float
    layers: int
    leg2_mm: float | None = None
    wall_side: str = "left"
    work_angle_spread_deg: float = 30.0

    @property
    def floor_leg_mm(self) -> float:
        return self.leg_mm

    @property
    def wall_leg_mm(self) -> float:
        return self.leg_mm if self.leg2_mm is None else self.leg2_mm

    def validate(self, label: Label = lambda f: f"multipass.{f}") -> None:
        _check(label("leg_mm"), self.leg_mm, 0.0, 50.0, lo_open=True)
        at_least(label("leg_mm"), self.leg_mm, LEG_MIN_MM, "mm")
        if self.leg2_mm is not None:
            _check(label("leg2_mm"), self.leg2_mm, 0.0, 50.0, lo_open=True)
            at_least(label("leg2_mm"), self.leg2_mm, LEG_MIN_MM, "mm")
        _check(label("layers"), self.layers, 1, 10)
        _check(label("work_angle_spread_deg"), self.work_angle_spread_deg, 0.0, 60.0)
        if self.wall_side not in WALL_SIDES:
            raise UserError(f"{label('wall_side')}: must be one of {'|'.join(WALL_SIDES)}, got {shown(self.wall_side)}")


def _check(label: str, value: float, lo: float, hi: float,
           lo_open: bool = False, hi_open: bool = False) -> None:
    ok = (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok or value != value:
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        shown_value = shown(value) if isinstance(value, int) else f"{value:g}"   # a 400-digit --layers has no :g
        raise UserError(f"{label}: must be in {interval}, got {shown_value}")


# ---- V-groove: the report's section 6.2/6.3 -------------------------------------------

def v_groove_width_mm(z_mm: float, angle_deg: float, root_gap_mm: float) -> float:
    """Groove width at height z above the root: W = G + 2·z·tan(α/2)."""
    return root_gap_mm + 2.0 * z_mm * math.tan(math.radians(angle_deg) / 2.0)


def pass_count(width_mm: float, bead_width_mm: float, overlap: float) -> int:
    """Pseudo-code 6.3: N = max(1, ceil((W - w) / (w·(1 - ov))) + 1).

    Ratios within ``COUNT_TOL`` of an integer are taken as that integer, so
    float noise in W never adds a bead.
    """
    step = bead_width_mm * (1.0 - overlap)
    ratio = (width_mm - bead_width_mm) / step
    return max(1, math.ceil(ratio - COUNT_TOL) + 1)


def layer_y_mm(width_mm: float, bead_width_mm: float, overlap: float) -> tuple[float, ...]:
    """Pseudo-code 6.3 bead centres, ascending y, centred on the groove axis.

    y_i = -span/2 + w/2 + i·step, i = 0..N-1, step = w·(1 - ov),
    span = w + (N - 1)·step.
    """
    n = pass_count(width_mm, bead_width_mm, overlap)
    step = bead_width_mm * (1.0 - overlap)
    span = bead_width_mm + (n - 1) * step
    return tuple(-span / 2.0 + bead_width_mm / 2.0 + i * step for i in range(n))


def text_pass_count(width_mm: float, bead_width_mm: float, overlap: float) -> int:
    """The report's text formula: N = ceil((W - w)/(w(1 - ov)) + 1), no lower clamp.

    For comparison only (docs/multipass.md): equal to :func:`pass_count`
    wherever the result is >= 1; it gives 0 or less for W <= w - step.
    """
    step = bead_width_mm * (1.0 - overlap)
    return math.ceil((width_mm - bead_width_mm) / step + 1.0 - COUNT_TOL)


def text_layer_y_mm(width_mm: float, bead_width_mm: float, overlap: float) -> tuple[float, ...]:
    """The report's text formula: Y_i = -(W - w)/2 + (i - 1)·w(1 - ov), i = 1..N.

    The first bead touches the -y wall; the set is not centred (comparison only).
    """
    step = bead_width_mm * (1.0 - overlap)
    n = text_pass_count(width_mm, bead_width_mm, overlap)
    return tuple(-(width_mm - bead_width_mm) / 2.0 + (i - 1) * step for i in range(1, n + 1))


def execution_order(n_beads: int, layer: int, order: str) -> list[int]:
    """Positions (0 = smallest y, or floor side for fillets) in execution order.

    ``left_to_right``: ascending; ``right_to_left``: descending;
    ``alternating``: ascending on odd layers, descending on even ones;
    ``outside_in``: outermost first, alternating sides, the middle last.
    """
    if order not in ORDERS:
        raise UserError(f"order: must be one of {'|'.join(ORDERS)}, got {order!r}")
    ascending = list(range(n_beads))
    if order == "left_to_right" or (order == "alternating" and layer % 2 == 1):
        return ascending
    if order in ("right_to_left", "alternating"):
        return ascending[::-1]
    out: list[int] = []
    lo, hi = 0, n_beads - 1
    while lo <= hi:
        out.append(lo)
        if hi != lo:
            out.append(hi)
        lo, hi = lo + 1, hi - 1
    return out


def layer_width_mm(spec: VGroove, layer: int) -> float:
    """Width used for ``layer``: measured, else W_n of 6.2 narrowed by shrinkage."""
    if layer <= len(spec.measured_widths_mm):
        return spec.measured_widths_mm[layer - 1]
    nominal = v_groove_width_mm(layer * spec.layer_height_mm, spec.angle_deg, spec.root_gap_mm)
    return nominal * (1.0 - spec.shrink_per_layer) ** (layer - 1)


def plan_v_groove(spec: VGroove, order: str = "left_to_right") -> tuple[BeadPass, ...]:
    """All beads of a V-groove, layer by layer, per the report's pseudo-code 6.3.

    Layer n sits at z = n·h; its beads are centred (:func:`layer_y_mm`) over
    the width of :func:`layer_width_mm`; torch work angle 0 (the taught torch).
    """
    spec.validate()
    passes: list[BeadPass] = []
    for layer in range(1, spec.layers + 1):
        ys = layer_y_mm(layer_width_mm(spec, layer), spec.bead_width_mm, spec.overlap)
        z = layer * spec.layer_height_mm
        for index, pos in enumerate(execution_order(len(ys), layer, order), start=1):
            passes.append(BeadPass(layer, index, ys[pos], z))
    return tuple(passes)


# ---- fillet ---------------------------------------------------------------------------

def fillet_face_angle_deg(floor_leg_mm: float, wall_leg_mm: float) -> float:
    """Angle of the weld-face normal from the floor: atan2(floor leg, wall leg).

    45 deg for equal legs; the taught (root-pass) torch lies along this normal.
    """
    return math.degrees(math.atan2(floor_leg_mm, wall_leg_mm))


def fillet_to_groove_yz(floor_mm: float, wall_mm: float, face_angle_deg: float,
                        wall_side: str = "left") -> tuple[float, float]:
    """Map fillet coordinates (along the floor, up the wall, from the root) to groove (y, z).

    The groove z axis is the face normal (angle θ from the floor), the wall
    lies on the ``wall_side`` (+y for "left"). For "left":
    y = -f·sin θ + w·cos θ, z = f·cos θ + w·sin θ.
    """
    th = math.radians(face_angle_deg)
    sign = 1.0 if wall_side == "left" else -1.0
    y = sign * (-floor_mm * math.sin(th) + wall_mm * math.cos(th))
    z = floor_mm * math.cos(th) + wall_mm * math.sin(th)
    return y, z


def fillet_layer_scale(layer: int, layers: int) -> float:
    """Linear scale of the weld face after ``layer`` layers: sqrt(k(k+1) / (N(N+1))).

    Layer k holds k beads; scaling the face so the cumulative area grows
    with the cumulative bead count k(k+1)/2 gives every bead the same area.
    """
    return math.sqrt(layer * (layer + 1) / (layers * (layers + 1)))


def plan_fillet(spec: Fillet, order: str = "left_to_right") -> tuple[BeadPass, ...]:
    """Beads of a fillet: layer k has k beads aimed along the previous face.

    Bead j (j = 1..k, floor side first) of layer k aims at the point of the
    previous layer's face (scale s_(k-1); the root for k = 1) a fraction
    t_j = (j - 0.5)/k from the floor toe to the wall toe. Work angle: the
    face normal, tilted by spread·(0.5 - t_j) toward the floor for floor-side
    beads (point the torch at the plate you want to wet). ``left_to_right``
    for fillets means floor to wall (each bead supports the next).
    """
    spec.validate()
    floor_leg, wall_leg = spec.floor_leg_mm, spec.wall_leg_mm
    face = fillet_face_angle_deg(floor_leg, wall_leg)
    # Rotating about +x by +β turns the torch direction (-z) toward +y.
    toward_floor = -1.0 if spec.wall_side == "left" else 1.0
    passes: list[BeadPass] = []
    for layer in range(1, spec.layers + 1):
        scale = fillet_layer_scale(layer - 1, spec.layers)
        beads = []
        for j in range(1, layer + 1):
            t = (j - 0.5) / layer
            y, z = fillet_to_groove_yz(scale * floor_leg * (1.0 - t), scale * wall_leg * t, face, spec.wall_side)
            beads.append((y, z, toward_floor * spec.work_angle_spread_deg * (0.5 - t) + 0.0))
        for index, pos in enumerate(execution_order(layer, layer, order), start=1):
            y, z, angle = beads[pos]
            passes.append(BeadPass(layer, index, y, z, angle))
    return tuple(passes)


# ---- area-based planner ---------------------------------------------------------------

def bead_area_mm2(wire_feed_m_min: float, wire_diameter_mm: float,
                  travel_speed_mm_s: float, efficiency: float) -> float:
    """Deposited cross-section A_bead ≈ WFS·A_wire/TS·η (report 6.1), mm²."""
    wfs_mm_s = wire_feed_m_min * 1000.0 / 60.0
    return wfs_mm_s * math.pi * wire_diameter_mm ** 2 / 4.0 / travel_speed_mm_s * efficiency


def v_groove_area_mm2(z0_mm: float, z1_mm: float, angle_deg: float, root_gap_mm: float) -> float:
    """Cross-section of the V-groove between heights z0 and z1: ∫ W(z) dz."""
    t = math.tan(math.radians(angle_deg) / 2.0)
    return root_gap_mm * (z1_mm - z0_mm) + t * (z1_mm ** 2 - z0_mm ** 2)


@dataclass(frozen=True)
class LayerFill:
    """One layer of the area plan: heights, beads and deposited/groove area ratio."""

    layer: int
    z_bottom_mm: float
    z_top_mm: float
    beads: int
    groove_area_mm2: float
    fill_ratio: float
    y_mm: tuple[float, ...]


def _height_for_area(z0_mm: float, area_mm2: float, angle_deg: float, root_gap_mm: float) -> float:
    """h with v_groove_area(z0, z0 + h) = area (root of t·h² + (2·t·z0 + G)·h - A = 0)."""
    t = math.tan(math.radians(angle_deg) / 2.0)
    b = 2.0 * t * z0_mm + root_gap_mm
    if t < 1e-12:
        return area_mm2 / b
    return 2.0 * area_mm2 / (b + math.sqrt(b * b + 4.0 * t * area_mm2))


def plan_v_groove_by_area(thickness_mm: float, angle_deg: float, root_gap_mm: float,
                          bead_width_mm: float, overlap: float, bead_area_mm2: float,
                          min_layer_height_mm: float = 0.5,
                          max_layer_height_mm: float = 6.0) -> tuple[LayerFill, ...]:
    """Choose layer heights and bead counts so N·A_bead fills each layer.

    From the root up: for N = 1, 2, ... the height h_N that makes the layer
    area N·A_bead; take the first N that is at least the pseudo-code count
    for the width at the layer top and whose h_N >= ``min_layer_height_mm``.
    h is capped at ``max_layer_height_mm`` (then N is the count for that
    width and the fill ratio differs from 1). The last layer ends at
    ``thickness_mm`` with enough beads to cover its area and width
    (fill ratio >= 1: reinforcement). fill_ratio = N·A_bead / groove area.
    """
    if bead_area_mm2 <= 0.0 or thickness_mm <= 0.0:
        raise UserError(f"bead area and thickness must be > 0, got {bead_area_mm2:g} mm², {thickness_mm:g} mm")
    layers: list[LayerFill] = []
    z0 = 0.0
    while z0 < thickness_mm - 1e-9:
        if len(layers) >= LAYERS_MAX:
            raise UserError(f"area plan: more than {LAYERS_MAX} layers; bead area {bead_area_mm2:g} mm² too small")
        n, h = 1, 0.0
        while n <= BEADS_MAX:
            h = _height_for_area(z0, n * bead_area_mm2, angle_deg, root_gap_mm)
            width = v_groove_width_mm(z0 + min(h, max_layer_height_mm), angle_deg, root_gap_mm)
            if h >= min_layer_height_mm and n >= pass_count(width, bead_width_mm, overlap):
                break
            n += 1
        if h > max_layer_height_mm:
            h = max_layer_height_mm
            n = pass_count(v_groove_width_mm(z0 + h, angle_deg, root_gap_mm), bead_width_mm, overlap)
        z1 = min(z0 + h, thickness_mm)
        area = v_groove_area_mm2(z0, z1, angle_deg, root_gap_mm)
        width = v_groove_width_mm(z1, angle_deg, root_gap_mm)
        if z1 >= thickness_mm - 1e-9:
            n = max(pass_count(width, bead_width_mm, overlap), math.ceil(area / bead_area_mm2 - COUNT_TOL))
        layers.append(LayerFill(len(layers) + 1, z0, z1, n, area, n * bead_area_mm2 / area,
                                _centred_y(n, bead_width_mm, overlap)))
        z0 = z1
    return tuple(layers)


def _centred_y(n: int, bead_width_mm: float, overlap: float) -> tuple[float, ...]:
    step = bead_width_mm * (1.0 - overlap)
    return tuple((i - (n - 1) / 2.0) * step for i in range(n))


# ---- groove frame -> base frame -------------------------------------------------------

def groove_offset_to_base_mm(seam: Seam, s_mm: float, y_mm: float, z_mm: float) -> Array:
    """Base-frame point (mm) of a groove-frame offset (y, z) at arc length ``s_mm``."""
    return seam.position_mm(s_mm) + seam.groove_frame(s_mm) @ np.array([0.0, y_mm, z_mm])


def groove_offsets_to_base_mm(seam: Seam, s_mm: ArrayLike, y_mm: ArrayLike, z_mm: ArrayLike) -> Array:
    """Vectorised :func:`groove_offset_to_base_mm`: arrays broadcast, result (..., 3)."""
    s, y, z = np.broadcast_arrays(np.asarray(s_mm, float), np.asarray(y_mm, float), np.asarray(z_mm, float))
    offset = np.stack([np.zeros_like(y), y, z], axis=-1)
    return seam.positions_mm(s) + np.einsum("...ij,...j->...i", seam.groove_frames(s), offset)


def bead_pose_base(seam: Seam, s_mm: float, bead: BeadPass) -> Array:
    """T_base_tcp (4, 4, metres) of a bead at ``s_mm``: offset and work angle applied.

    The taught tool orientation at s is rotated by ``bead.work_angle_deg``
    about the groove x axis (expressed in the base frame).
    """
    return np.array(bead_pose_rows(seam, s_mm, bead))


def bead_pose_rows(seam: Seam, s_mm: float, bead: BeadPass) -> list[list[float]]:
    """:func:`bead_pose_base` as four rows of four plain floats (the per-tick path), the same numbers."""
    rotation, frame = seam.rotation_and_groove_rows(s_mm)
    if bead.work_angle_deg:
        f = np.array(frame)
        rotation = (f @ rotx(math.radians(bead.work_angle_deg)) @ f.T @ np.array(rotation)).tolist()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation
    # (position + y * frame_y + z * frame_z) / 1000 per component.
    y_mm, z_mm = bead.y_mm, bead.z_mm
    (_, fy0, fz0), (_, fy1, fz1), (_, fy2, fz2) = frame
    p0, p1, p2 = seam.position_floats_mm(s_mm)
    return [[r00, r01, r02, (p0 + fy0 * y_mm + fz0 * z_mm) / 1000.0],
            [r10, r11, r12, (p1 + fy1 * y_mm + fz1 * z_mm) / 1000.0],
            [r20, r21, r22, (p2 + fy2 * y_mm + fz2 * z_mm) / 1000.0],
            [0.0, 0.0, 0.0, 1.0]]


def passes_as_rows(passes: Sequence[BeadPass]) -> list[dict[str, float | int]]:
    """The ``weldemu multipass --json`` rows: layer, index, y_mm, z_mm."""
    return [{"layer": p.layer, "index": p.index, "y_mm": p.y_mm, "z_mm": p.z_mm} for p in passes]
