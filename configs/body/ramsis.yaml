# Kinematic tables of the RAMSIS inner model (Bandouch 2010, thesis chapter 3).
# Angles in degrees, lengths in millimetres, exactly as printed in the thesis.
#
# parts: Table 3.1 (hierarchy, base rotation r~, limits rmin/rmax, permutations P' and P'')
#        + Table 3.2 (offset t of the part origin in its parent's coordinates, as an
#        expression of the inner lengths l1..l43) + Table 3.4 (vmax, deg/s).
# Permutation names follow eqs 3.11/3.12; "_" marks a negated axis:
#   I, yx_z, _xy_z, y_z_x, yzx, x_z_y (= [[1,0,0],[0,0,1],[0,-1,0]]), x_zy (= [[1,0,0],[0,0,-1],[0,1,0]]).
# Table 3.1 prints P_{xz y-bar} for the knees/elbows; eq 3.12 only defines x_z_y and x_zy, and
# P'' = P'^T makes P'·R·P'' a proper change of basis, so P' = x_z_y is used (NOTES §2).
# The successor BRK/OHW listed for OHW and KO in Table 3.1 ("UBW") is a misprint; the
# hierarchy below follows the predecessor column, which is consistent.
parts:
  - {name: BEC, parent: null, offset: ["0", "0", "0"],               base: [0, 0, 0],     rmin: [-180, -180, -180], rmax: [180, 180, 180], P1: I,     P2: I,    vmax: [125.0, 35.0, 125.0]}
  - {name: ULW, parent: BEC, offset: ["l1", "-l2", "0"],             base: [0, 0, 0],     rmin: [0, -12, -25],      rmax: [0, 12, 11],       P1: I,     P2: I,    vmax: [0.0, 32.5, 17.5]}
  - {name: OLW, parent: ULW, offset: ["l6", "0.37*l6", "0"],         base: [0, 0, 0],     rmin: [-12, -18, -24],    rmax: [12, 18, 30],      P1: I,     P2: I,    vmax: [40.0, 7.5, 12.5]}
  - {name: UBW, parent: OLW, offset: ["l7", "-0.17*l7", "0"],        base: [0, 0, 0],     rmin: [-12, -18, -12],    rmax: [12, 18, 20],      P1: I,     P2: I,    vmax: [42.5, 40.0, 25.0]}
  - {name: OBW, parent: UBW, offset: ["l8", "-0.3*l8", "0"],         base: [0, 0, 0],     rmin: [-24, -18, -22],    rmax: [24, 18, 36],      P1: I,     P2: I,    vmax: [47.5, 12.5, 42.5]}
  - {name: UHW, parent: OBW, offset: ["l9", "-0.18*l9", "0"],        base: [0, 0, 0],     rmin: [-22, -22, -32],    rmax: [22, 22, 28],      P1: I,     P2: I,    vmax: [7.5, 17.5, 5.0]}
  - {name: BRK, parent: UHW, offset: ["l11", "0.23*l11", "0"],       base: [0, 0, 0],     rmin: [0, 0, -1],         rmax: [0, 0, 1],         P1: yx_z,  P2: I,    vmax: [0.0, 0.0, 0.0]}
  - {name: OHW, parent: UHW, offset: ["l10", "0.23*l10", "0"],       base: [0, 0, 0],     rmin: [-30, -22, -36],    rmax: [30, 22, 32],      P1: I,     P2: I,    vmax: [100.0, 70.0, 180.0]}
  - {name: KO,  parent: OHW, offset: ["l15", "0.29*l15", "0"],       base: [0, 0, 0],     rmin: [-42, -16, -22],    rmax: [42, 16, 25],      P1: I,     P2: I,    vmax: [312.5, 15.0, 22.5]}
  - {name: SEH, parent: KO,  offset: ["0.24*l16", "l17", "0"],       base: [0, 0, -17.5], rmin: [0, 0, 0],          rmax: [0, 0, 0],         P1: yx_z,  P2: I,    vmax: [0.0, 0.0, 0.0]}
  - {name: OSL, parent: BEC, offset: ["0", "0", "0.5*l3"],           base: [0, 0, 0],     rmin: [-73, -50, -30],    rmax: [51, 55, 134],     P1: _xy_z, P2: I,    vmax: [505.0, 145.0, 342.5]}
  - {name: USL, parent: OSL, offset: ["l20", "0", "0"],              base: [0, 0, 0],     rmin: [-63, -10, 0],      rmax: [55, 160, 0],      P1: x_z_y, P2: x_zy, vmax: [290.0, 280.0, 0.0]}
  - {name: FUL, parent: USL, offset: ["l21", "0", "0"],              base: [0, 0, 90],    rmin: [-35, 0, -58],      rmax: [39, 0, 47],       P1: I,     P2: I,    vmax: [440.0, 0.0, 375.0]}
  - {name: FBL, parent: FUL, offset: ["l22", "-l23", "0"],           base: [0, 0, 0],     rmin: [0, 0, -45],        rmax: [0, 0, 80],        P1: I,     P2: I,    vmax: [0.0, 0.0, 0.0]}
  - {name: OSR, parent: BEC, offset: ["0", "0", "-0.5*l3"],          base: [0, 0, 0],     rmin: [-51, -55, -30],    rmax: [73, 50, 134],     P1: _xy_z, P2: I,    vmax: [505.0, 145.0, 342.5]}
  - {name: USR, parent: OSR, offset: ["l25", "0", "0"],              base: [0, 0, 0],     rmin: [-55, -10, 0],      rmax: [63, 160, 0],      P1: x_z_y, P2: x_zy, vmax: [290.0, 280.0, 0.0]}
  - {name: FUR, parent: USR, offset: ["l26", "0", "0"],              base: [0, 0, 90],    rmin: [-39, 0, -58],      rmax: [35, 0, 47],       P1: I,     P2: I,    vmax: [440.0, 0.0, 375.0]}
  - {name: FBR, parent: FUR, offset: ["l27", "-l28", "0"],           base: [0, 0, 0],     rmin: [0, 0, -45],        rmax: [0, 0, 80],        P1: I,     P2: I,    vmax: [0.0, 0.0, 0.0]}
  - {name: SBL, parent: BRK, offset: ["l12", "0", "-0.5*l14"],       base: [0, -10, 0],   rmin: [-29, -30, -18],    rmax: [14, 24, 41],      P1: y_z_x, P2: I,    vmax: [0.0, 135.0, 77.5]}
  - {name: OAL, parent: SBL, offset: ["l30", "-l31", "l32"],         base: [0, 0, 0],     rmin: [-95, -89, -118],   rmax: [95, 89, 150],     P1: I,     P2: I,    vmax: [277.5, 240.0, 190.0]}
  - {name: UAL, parent: OAL, offset: ["l33", "0", "0"],              base: [0, 0, 0],     rmin: [-149, -158, 0],    rmax: [116, 10, 0],      P1: x_z_y, P2: x_zy, vmax: [945.0, 475.0, 0.0]}
  - {name: HAL, parent: UAL, offset: ["l34", "0", "0"],              base: [0, 0, 0],     rmin: [0, -120, -59],     rmax: [0, 110, 42],      P1: I,     P2: I,    vmax: [0.0, 650.0, 400.0]}
  - {name: FIL, parent: HAL, offset: ["l35", "0", "0"],              base: [0, 0, 0],     rmin: [0, -102, 0],       rmax: [0, 12, 0],        P1: I,     P2: I,    vmax: [0.0, 795.0, 0.0]}
  - {name: SBR, parent: BRK, offset: ["l12", "0", "0.5*l14"],        base: [0, 10, 0],    rmin: [-14, -24, -18],    rmax: [29, 30, 41],      P1: yzx,   P2: I,    vmax: [0.0, 135.0, 77.5]}
  - {name: OAR, parent: SBR, offset: ["l37", "-l38", "-l39"],        base: [0, 0, 0],     rmin: [-95, -89, -118],   rmax: [95, 89, 150],     P1: I,     P2: I,    vmax: [277.5, 240.0, 190.0]}
  - {name: UAR, parent: OAR, offset: ["l40", "0", "0"],              base: [0, 0, 0],     rmin: [-116, -158, 0],    rmax: [149, 10, 0],      P1: x_z_y, P2: x_zy, vmax: [945.0, 475.0, 0.0]}
  - {name: HAR, parent: UAR, offset: ["l41", "0", "0"],              base: [0, 0, 0],     rmin: [0, -120, -59],     rmax: [0, 110, 42],      P1: I,     P2: I,    vmax: [0.0, 650.0, 400.0]}
  - {name: FIR, parent: HAR, offset: ["l42", "0", "0"],              base: [0, 0, 0],     rmin: [0, -102, 0],       rmax: [0, 12, 0],        P1: I,     P2: I,    vmax: [0.0, 795.0, 0.0]}

# Table 3.2, lower right column: endpoints without a coordinate system of their own.
endpoints:
  - {name: BEC', parent: BEC, offset: ["-l4", "-l5", "0"],                 description: pelvis reference point}
  - {name: KO',  parent: KO,  offset: ["l16", "0.23*l17", "0"],            description: top of skull}
  - {name: KO'', parent: KO,  offset: ["0.24*l16", "l17", "0.5*l18"],      description: left eye}
  - {name: KO''', parent: KO, offset: ["0.24*l16", "l17", "-0.5*l18"],     description: right eye}
  - {name: SEH', parent: SEH, offset: ["l19", "0", "0"],                   description: focal direction endpoint (not anatomical)}
  - {name: FBL', parent: FBL, offset: ["l24", "0", "0"],                   description: left toes}
  - {name: FBR', parent: FBR, offset: ["l29", "0", "0"],                   description: right toes}
  - {name: FIL', parent: FIL, offset: ["l36", "0", "0"],                   description: left fingertips}
  - {name: FIR', parent: FIR, offset: ["l43", "0", "0"],                   description: right fingertips}

# Table 3.3: anthropometric mean lengths l1..l43 of the male model (mm).
mean_lengths_mm: [42.00, 58.00, 162.00, 19.90, 18.80, 83.00, 100.00, 123.00, 108.00, 129.79,
                  61.00, 86.17, 0.00, 50.00, 64.20, 153.50, 104.10, 63.00, 500.00, 429.00,
                  422.00, 142.00, 72.00, 70.00, 429.00, 422.00, 142.00, 72.00, 70.00, 159.00,
                  62.00, 0.00, 283.00, 246.00, 90.00, 100.00, 159.00, 62.00, 0.00, 283.00,
                  246.00, 90.00, 100.00]

# Spine coupling (eqs 3.22-3.28): each group is driven by one q = (qt, qn, qb) in [0, 1].
spine_groups:
  LS: [ULW, OLW]
  US: [UBW, OBW, UHW]
  HS: [OHW, KO]

# The thesis's model frame has +x up, +y to the front, +z to the subject's left.  Our world
# frame is z-up; this rotation maps model axes to world axes (columns = model x, y, z in world
# coordinates), so that the zero pelvis rotation stands upright facing +y.
world_from_model: [[0, 0, -1],
                   [0, 1, 0],
                   [1, 0, 0]]

# Pelvis translation has no entry in Table 3.4; this is our assumption (m/s per axis).
pelvis_vmax_m_per_s: [1.5, 1.5, 1.5]
# Per-frame standard deviations are capped at this value (deg), thesis 3.3.2 / NOTES §2.
sigma_cap_deg: 12.5
