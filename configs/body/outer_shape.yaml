# Outer shape of our own design (the RAMSIS surface mesh is proprietary, NOTES §4):
# ellipsoids rigidly attached to body parts, axis-aligned with the part coordinate system
# (t towards the next joint, n to the front, b = t x n).  Centres and semi-axes are linear
# expressions of the inner lengths l1..l43 in millimetres, so the outer shape follows the
# skeleton.  Entries with "{S}" in the part name are instantiated for S = L and S = R.
# 24 ellipsoids in all.
ellipsoids:
  - {name: pelvis,      part: BEC,    centre: ["25", "-15", "0"],          radii: ["115", "105", "1.06*l3"]}
  - {name: abdomen,     part: ULW,    centre: ["0.9*l6", "55", "0"],       radii: ["95", "105", "0.88*l3"]}
  - {name: lower_chest, part: UBW,    centre: ["0.55*l7+0.3*l8", "75", "0"], radii: ["125", "110", "0.92*l3"]}
  - {name: upper_chest, part: OBW,    centre: ["0.55*l8", "70", "0"],      radii: ["0.85*l8+0.5*l9", "100", "0.98*l3"]}
  - {name: neck,        part: OHW,    centre: ["0.5*l15", "20", "0"],      radii: ["0.9*l15", "52", "52"]}
  - {name: head,        part: KO,     centre: ["0.36*l16", "0.38*l17", "0"], radii: ["0.72*l16", "0.96*l17", "1.24*l18"]}
  - {name: "shoulder_{S}", part: "OA{S}", centre: ["0", "0", "0"],           radii: ["62", "55", "55"]}
  - {name: "upper_arm_{S}", part: "OA{S}", centre: ["0.5*l33", "0", "0"],   radii: ["0.56*l33", "48", "48"]}
  - {name: "forearm_{S}", part: "UA{S}", centre: ["0.5*l34", "0", "0"],     radii: ["0.56*l34", "38", "40"]}
  - {name: "hand_{S}",    part: "HA{S}", centre: ["0.55*l35", "0", "0"],    radii: ["0.65*l35", "22", "44"]}
  - {name: "fingers_{S}", part: "FI{S}", centre: ["0.5*l36", "0", "0"],     radii: ["0.58*l36", "14", "40"]}
  - {name: "thigh_{S}",   part: "OS{S}", centre: ["0.5*l20", "0", "0"],     radii: ["0.58*l20", "82", "82"]}
  - {name: "shank_{S}",   part: "US{S}", centre: ["0.5*l21", "0", "0"],     radii: ["0.56*l21", "56", "56"]}
  - {name: "foot_{S}",    part: "FU{S}", centre: ["0.42*l22", "-0.52*l23", "0"], radii: ["0.86*l22", "0.5*l23+12", "46"]}
  - {name: "toes_{S}",    part: "FB{S}", centre: ["0.45*l24", "-8", "0"],   radii: ["0.6*l24", "20", "46"]}
