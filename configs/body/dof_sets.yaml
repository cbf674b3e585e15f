# Named sets of active pose parameters (thesis 3.3.1, Fig 3.8; NOTES §2).
# Parameter names: "BEC.tx|ty|tz" (pelvis translation, metres), "<PART>.rt|rn|rb" (rotation
# about the part's t, n, b axis, radians), and with spine_coupled "LS|US|HS.qt|qn|qb" (coupled
# spine parameters in [0, 1], eqs 3.22-3.28).  A set is every free parameter (rmin != rmax)
# minus `exclude`; excluded parameters keep the value of the template pose.
# Real sizes: full 65, coupled 54, tracking 41, tracking_upright 38.
full:
  spine_coupled: false
  exclude: []
coupled:
  spine_coupled: true
  exclude: []
tracking:
  description: coupled spine, no chest/shoulder-blade torsion, feet, hands or fingers (thesis Fig 3.8b)
  spine_coupled: true
  exclude: [BRK.rb, SBL.rt, SBR.rt, FUL.rt, FUR.rt, FBL.rb, FBR.rb,
            HAL.rn, HAL.rb, HAR.rn, HAR.rb, FIL.rn, FIR.rn]
tracking_upright:
  description: tracking without the lower spine, for upright motion such as walking
  spine_coupled: true
  exclude: [BRK.rb, SBL.rt, SBR.rt, FUL.rt, FUR.rt, FBL.rb, FBR.rb,
            HAL.rn, HAL.rb, HAR.rn, HAR.rb, FIL.rn, FIR.rn, LS.qt, LS.qn, LS.qb]
