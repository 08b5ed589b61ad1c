"""``weldemu multipass``: bead offsets (groove frame, mm) of a V-groove or a fillet."""
from __future__ import annotations

import argparse
import json

from canbus.errors import UserError
from firmware_py.pattern.multipass import (BEAD_WIDTH_MIN_MM, LAYER_HEIGHT_MIN_MM, LEG_MIN_MM, ORDERS, WALL_SIDES,
                                           Fillet, VGroove, passes_as_rows, plan_fillet, plan_v_groove)
from weldemu.numbers import fixed

HELP = "plan multi-pass bead offsets (y across, z up from the root, mm) for a V-groove or fillet"

V_FLAGS = ("angle_deg", "root_gap_mm", "bead_width_mm", "layer_height_mm", "overlap", "layers")
FILLET_FLAGS = ("leg_mm", "layers")


def _flag(field: str) -> str:
    return "--" + field.replace("_", "-")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--groove", choices=("v", "fillet"), default="v", help="groove type (default v)")
    parser.add_argument("--angle-deg", type=float, help="V: included groove angle α")
    parser.add_argument("--root-gap-mm", type=float, help="V: root gap G")
    parser.add_argument("--bead-width-mm", type=float, help=f"V: bead width w, at least {BEAD_WIDTH_MIN_MM:g}")
    parser.add_argument("--layer-height-mm", type=float, help=f"V: layer height h, at least {LAYER_HEIGHT_MIN_MM:g}")
    parser.add_argument("--overlap", type=float, help="V: bead overlap ratio ov in [0, 1)")
    parser.add_argument("--layers", type=int, help="number of layers")
    parser.add_argument("--shrink-per-layer", type=float, default=0.0,
                        help="V: transverse shrinkage, width × (1-k)^(n-1) (default 0)")
    parser.add_argument("--leg-mm", type=float,
                        help=f"fillet: floor leg (both legs if --leg2-mm is absent), at least {LEG_MIN_MM:g}")
    parser.add_argument("--leg2-mm", type=float, help=f"fillet: wall leg (unequal-leg fillet), at least {LEG_MIN_MM:g}")
    parser.add_argument("--wall-side", choices=WALL_SIDES, default="left", help="fillet: wall on +y (left) or -y")
    parser.add_argument("--order", choices=ORDERS, default="left_to_right", help="pass order within a layer")
    parser.add_argument("--json", action="store_true", help='print {"passes": [{layer, index, y_mm, z_mm}, ...]}')


def _require(args: argparse.Namespace, names: tuple[str, ...], groove: str) -> None:
    for name in names:
        if getattr(args, name) is None:
            raise UserError(f"{_flag(name)}: required for --groove {groove}")


def main(args: argparse.Namespace) -> int:
    if args.groove == "v":
        _require(args, V_FLAGS, "v")
        spec = VGroove(args.angle_deg, args.root_gap_mm, args.bead_width_mm, args.layer_height_mm,
                       args.overlap, args.layers, args.shrink_per_layer)
        spec.validate(_flag)
        passes = plan_v_groove(spec, args.order)
    else:
        _require(args, FILLET_FLAGS, "fillet")
        spec = Fillet(args.leg_mm, args.layers, args.leg2_mm, args.wall_side)
        spec.validate(_flag)
        passes = plan_fillet(spec, args.order)
    if args.json:
        print(json.dumps({"passes": passes_as_rows(passes)}))
        return 0
    print(f"{'layer':>5} {'index':>5} {'y_mm':>9} {'z_mm':>9} {'work_angle_deg':>14}")
    for p in passes:
        print(f"{p.layer:>5} {p.index:>5} {fixed(p.y_mm):>9} {fixed(p.z_mm):>9} {fixed(p.work_angle_deg, 2):>14}")
    print(f"{len(passes)} passes in {passes[-1].layer} layers (groove frame: y across, +y left of travel; z up from the root)")
    return 0
