"""Multi-pass planning against hand-computed numbers (report sections 6.1-6.3).

Reference groove: α = 60°, G = 2, w = 8, h = 3, ov = 0.5 (step 4 mm), tan 30° = 0.577350.
  layer 1: z = 3,  W = 2 + 6·tan30  = 5.464102,  (W - w)/step = -0.633975
  layer 2: z = 6,  W = 8.928203,   ratio 0.232051
  layer 3: z = 9,  W = 12.392305,  ratio 1.098076
  layer 4: z = 12, W = 15.856406,  ratio 1.964102
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from canbus.errors import UserError
from firmware_py.pattern.multipass import (BeadPass, Fillet, VGroove, bead_area_mm2, bead_pose_base,
                                           execution_order, fillet_layer_scale, fillet_to_groove_yz,
                                           groove_offset_to_base_mm, layer_y_mm, pass_count, plan_fillet,
                                           plan_v_groove, plan_v_groove_by_area, text_layer_y_mm,
                                           text_pass_count, v_groove_width_mm)
from firmware_py.pattern.seam import Seam, TeachPoint
from weldemu.cli import main as cli_main

REF = VGroove(angle_deg=60, root_gap_mm=2, bead_width_mm=8, layer_height_mm=3, overlap=0.5, layers=4)
WIDTHS = (5.464102, 8.928203, 12.392305, 15.856406)


def test_widths_and_counts_by_hand():
    for n, width in enumerate(WIDTHS, start=1):
        assert v_groove_width_mm(3.0 * n, 60, 2) == pytest.approx(width, abs=1e-6)
    assert [pass_count(w, 8, 0.5) for w in WIDTHS] == [1, 2, 3, 3]


def test_pseudo_code_beads_are_centred():
    assert layer_y_mm(WIDTHS[0], 8, 0.5) == pytest.approx((0.0,))
    assert layer_y_mm(WIDTHS[1], 8, 0.5) == pytest.approx((-2.0, 2.0))
    assert layer_y_mm(WIDTHS[2], 8, 0.5) == pytest.approx((-4.0, 0.0, 4.0))


def test_text_formula_is_wall_aligned_not_centred():
    # Y_i = -(W - w)/2 + (i - 1)·4: layer 1 one bead at +1.267949 (off-centre),
    # layer 2 at -0.464102, 3.535898; layer 3 at -2.196152, 1.803848, 5.803848.
    assert text_pass_count(WIDTHS[0], 8, 0.5) == 1
    assert text_layer_y_mm(WIDTHS[0], 8, 0.5) == pytest.approx((1.267949,), abs=1e-6)
    assert text_layer_y_mm(WIDTHS[1], 8, 0.5) == pytest.approx((-0.464102, 3.535898), abs=1e-6)
    assert text_layer_y_mm(WIDTHS[2], 8, 0.5) == pytest.approx((-2.196152, 1.803848, 5.803848), abs=1e-6)


def test_counts_agree_except_below_one_bead():
    # ceil(x + 1) = ceil(x) + 1: the two formulas only differ where the pseudo-code clamps.
    # The clamp acts for (W - w)/step <= -1, i.e. W <= w - step = 4 mm.
    for width in np.linspace(4.25, 40.0, 144):
        assert text_pass_count(width, 8, 0.5) == pass_count(width, 8, 0.5)
    assert text_pass_count(4.0, 8, 0.5) == 0 and pass_count(4.0, 8, 0.5) == 1
    assert text_pass_count(0.0, 8, 0.5) == -1 and pass_count(0.0, 8, 0.5) == 1


def test_integer_ratio_does_not_add_a_bead_from_float_noise():
    assert pass_count(16.0, 8, 0.5) == 3 and pass_count(16.0 + 1e-12, 8, 0.5) == 3
    assert pass_count(16.001, 8, 0.5) == 4


def test_plan_v_groove_left_to_right():
    passes = plan_v_groove(REF)
    expected = [(1, 1, 0.0, 3.0), (2, 1, -2.0, 6.0), (2, 2, 2.0, 6.0), (3, 1, -4.0, 9.0), (3, 2, 0.0, 9.0),
                (3, 3, 4.0, 9.0), (4, 1, -4.0, 12.0), (4, 2, 0.0, 12.0), (4, 3, 4.0, 12.0)]
    assert [(p.layer, p.index) for p in passes] == [e[:2] for e in expected]
    assert [v for p in passes for v in (p.y_mm, p.z_mm)] == pytest.approx([v for e in expected for v in e[2:]])


def test_orders():
    assert execution_order(5, 1, "outside_in") == [0, 4, 1, 3, 2]
    assert execution_order(4, 1, "outside_in") == [0, 3, 1, 2]
    assert execution_order(3, 1, "alternating") == [0, 1, 2] and execution_order(3, 2, "alternating") == [2, 1, 0]
    assert execution_order(3, 1, "right_to_left") == [2, 1, 0]
    layer3 = [p.y_mm for p in plan_v_groove(REF, "outside_in") if p.layer == 3]
    assert layer3 == pytest.approx([-4.0, 4.0, 0.0])
    layer2 = [p.y_mm for p in plan_v_groove(REF, "alternating") if p.layer == 2]
    assert layer2 == pytest.approx([2.0, -2.0])


def test_shrinkage_and_measured_width():
    # Layer 3 with 10 % shrinkage per layer: 12.392305·0.81 = 10.037767 -> ratio 0.509 -> 2 beads.
    shrunk = VGroove(60, 2, 8, 3, 0.5, 3, shrink_per_layer=0.1)
    assert sum(1 for p in plan_v_groove(shrunk) if p.layer == 3) == 2
    measured = VGroove(60, 2, 8, 3, 0.5, 3, measured_widths_mm=(5.0, 16.5))
    counts = [sum(1 for p in plan_v_groove(measured) if p.layer == n) for n in (1, 2, 3)]
    assert counts == [1, 4, 3]   # 16.5 mm: ratio 2.125 -> 4 beads; layer 3 back to the prediction


def test_validation_names_the_field():
    with pytest.raises(UserError, match=r"multipass\.overlap: must be in \[0, 1\), got 1"):
        VGroove(60, 2, 8, 3, 1.0, 4).validate()
    with pytest.raises(UserError, match=r"--layers: must be in \[1, 50\], got 0"):
        VGroove(60, 2, 8, 3, 0.5, 0).validate(lambda f: "--" + f.replace("_", "-"))


# ---- fillet ------------------------------------------------------------------------------

def test_fillet_equal_legs_by_hand():
    # Face scales sqrt(k(k+1)/12): 0, 0.408248, 0.707107 for N = 3; 10 mm legs, θ = 45°.
    passes = plan_fillet(Fillet(leg_mm=10.0, layers=3))
    assert [p.layer for p in passes] == [1, 2, 2, 3, 3, 3]
    assert (passes[0].y_mm, passes[0].z_mm, passes[0].work_angle_deg) == pytest.approx((0, 0, 0))
    # Layer 2 on the face at 4.082483 mm legs, t = 1/4 and 3/4:
    # y = (w - f)/√2 = (1.020621 - 3.061862)/√2 = -1.443376, z = 4.082483/√2 = 2.886751.
    assert [v for p in passes[1:3] for v in (p.y_mm, p.z_mm)] == pytest.approx(
        [-1.443376, 2.886751, 1.443376, 2.886751], abs=1e-6)
    # Layer 3 on the face at 7.071068 mm legs: z = 5, y = ±10/3 and 0; work angles ∓10°, 0 (spread 30°).
    assert [v for p in passes[3:] for v in (p.y_mm, p.z_mm, p.work_angle_deg)] == pytest.approx(
        [-10 / 3, 5.0, -10.0, 0.0, 5.0, 0.0, 10 / 3, 5.0, 10.0])


def test_fillet_unequal_legs_beads_lie_on_the_face():
    spec = Fillet(leg_mm=12.0, leg2_mm=6.0, layers=3)
    # Face normal from the floor: atan2(12, 6) = 63.434949°; the root-to-face distance of the
    # full weld is the altitude 12·6/√(12² + 6²) = 5.366563 mm.
    for p in plan_fillet(spec):
        scale = fillet_layer_scale(p.layer - 1, 3)
        assert p.z_mm == pytest.approx(scale * 5.366563, abs=1e-6)
    assert fillet_to_groove_yz(12.0, 0.0, 63.434949) == pytest.approx((-10.733126, 5.366563), abs=1e-6)
    assert fillet_to_groove_yz(0.0, 6.0, 63.434949) == pytest.approx((2.683282, 5.366563), abs=1e-6)
    right = plan_fillet(Fillet(leg_mm=12.0, leg2_mm=6.0, layers=3, wall_side="right"))
    assert [p.y_mm for p in right] == pytest.approx([-p.y_mm for p in plan_fillet(spec)])


def test_fillet_every_bead_has_the_same_area():
    for layers in (2, 3, 5):
        per_bead = [(fillet_layer_scale(k, layers) ** 2 - fillet_layer_scale(k - 1, layers) ** 2) / k
                    for k in range(1, layers + 1)]
        assert per_bead == pytest.approx([2.0 / (layers * (layers + 1))] * layers)


# ---- area planner ------------------------------------------------------------------------

def test_bead_area_formula():
    # 6 m/min = 100 mm/s; Ø1.2 mm wire = 1.130973 mm²; /5 mm/s · 0.9 = 20.357520 mm².
    assert bead_area_mm2(6.0, 1.2, 5.0, 0.9) == pytest.approx(20.357520, abs=1e-6)


def test_area_plan_fills_the_groove():
    a_bead = 20.357520
    layers = plan_v_groove_by_area(12.0, 60, 2, 8, 0.5, a_bead)
    # Total: G·T + T²·tan30 = 24 + 144·0.577350 = 107.138439 mm².
    assert sum(lay.groove_area_mm2 for lay in layers) == pytest.approx(107.138439, abs=1e-5)
    # Layer 1, one bead: 0.577350·h² + 2h = 20.357520 -> h = (-2 + √(4 + 4·0.57735·20.35752))/1.154701 = 4.453437.
    assert (layers[0].beads, layers[0].z_top_mm, layers[0].fill_ratio) == pytest.approx((1, 4.453437, 1.0), abs=1e-5)
    # Layer 2 from z0 = 4.453437 (b = 2·t·z0 + G = 7.142381): 1 bead -> top 6.8424, W 9.9009 needs 2;
    # 2 beads -> top 8.6978, W 12.0433 needs 3; 3 beads -> top 10.269659, W 13.8584 needs 3.
    assert (layers[1].beads, layers[1].fill_ratio) == (3, pytest.approx(1.0))
    assert layers[1].z_top_mm == pytest.approx(10.269659, abs=1e-5)
    # Cap: 2·(12 - 10.269659) + t·(144 - 10.269659²) = 25.708357 mm²; W(12) needs 3 beads:
    # fill 3·20.35752/25.708357 = 2.375592 (reinforcement, or a faster cap).
    assert len(layers) == 3 and layers[2].z_top_mm == 12.0 and layers[2].beads == 3
    assert layers[2].groove_area_mm2 == pytest.approx(25.708357, abs=1e-5)
    assert layers[2].fill_ratio == pytest.approx(2.375592, abs=1e-5)


# ---- groove frame to base ----------------------------------------------------------------

def test_offsets_map_to_base_along_the_seam():
    down = (180.0, 0.0, 0.0)
    along_x = Seam([TeachPoint((400, 0, 100), down), TeachPoint((500, 0, 100), down)])
    assert groove_offset_to_base_mm(along_x, 50.0, 2.0, 3.0) == pytest.approx([450, 2, 103])
    along_y = Seam([TeachPoint((450, -190, 100), down), TeachPoint((450, 190, 100), down)])
    assert groove_offset_to_base_mm(along_y, 190.0, 2.0, 3.0) == pytest.approx([448, 0, 103])
    pose = bead_pose_base(along_x, 50.0, BeadPass(3, 1, -4.0, 9.0, work_angle_deg=10.0))
    assert pose[:3, 3] == pytest.approx([0.450, -0.004, 0.109])
    s10, c10 = math.sin(math.radians(10)), math.cos(math.radians(10))
    assert pose[:3, 2] == pytest.approx([0.0, s10, -c10])   # torch tilted toward +y


# ---- CLI ---------------------------------------------------------------------------------

V_ARGS = ["multipass", "--groove", "v", "--angle-deg", "60", "--root-gap-mm", "2", "--bead-width-mm", "8",
          "--layer-height-mm", "3", "--overlap", "0.5", "--layers", "4"]


def test_cli_json(capsys):
    assert cli_main(V_ARGS + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["passes"]
    assert [list(p) for p in out["passes"]] == [["layer", "index", "y_mm", "z_mm"]] * 9
    layer3 = out["passes"][3:6]
    assert [(p["layer"], p["index"]) for p in layer3] == [(3, 1), (3, 2), (3, 3)]
    assert [v for p in layer3 for v in (p["y_mm"], p["z_mm"])] == pytest.approx([-4.0, 9.0, 0.0, 9.0, 4.0, 9.0])


def test_cli_fillet_and_text(capsys):
    assert cli_main(["multipass", "--groove", "fillet", "--leg-mm", "10", "--layers", "2", "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["passes"]) == 3
    assert cli_main(V_ARGS + ["--order", "outside_in"]) == 0
    assert "9 passes in 4 layers" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--overlap", "1.5"], "weldemu multipass: error: --overlap: must be in [0, 1), got 1.5"),
    (["--bead-width-mm", "-8"], "weldemu multipass: error: --bead-width-mm: must be in (0, 50], got -8"),
])
def test_cli_bad_values_one_line(args, message):
    argv = list(V_ARGS)
    flag = args[0]
    argv[argv.index(flag) + 1] = args[1]
    proc = subprocess.run([sys.executable, "-m", "weldemu"] + argv, capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.strip() == message and proc.stdout == ""


def test_cli_missing_flag(capsys):
    assert cli_main(["multipass", "--groove", "fillet", "--layers", "2"]) == 2
    assert capsys.readouterr().err.strip() == "weldemu multipass: error: --leg-mm: required for --groove fillet"


def test_vectorised_offsets_match_scalar():
    from firmware_py.pattern.multipass import groove_offsets_to_base_mm

    seam = Seam([TeachPoint((450, -100, 80), (180, 0, 0)), TeachPoint((450, 100, 80), (180, 0, 0)),
                 TeachPoint((550, 100, 80), (180, 0, 90))])
    s = np.linspace(0.0, seam.length_mm, 31)
    out = groove_offsets_to_base_mm(seam, s, -4.0, 9.0)
    assert out == pytest.approx(np.array([groove_offset_to_base_mm(seam, x, -4.0, 9.0) for x in s]))
