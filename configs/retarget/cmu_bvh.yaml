# Joint correspondence: the CMU BVH conversion (joints hip, abdomen, chest, neck, head,
# l/rCollar, l/rShldr, l/rForeArm, l/rHand, l/rThigh, l/rShin, l/rFoot, ...) -> our model.
# A source name is the BVH joint's position; "<joint>_end" is its End Site.
# Not used: hip (the BVH root sits between the buttocks, not on the hip line), buttocks,
# thumbs and the single finger segments other than the middle finger.
source: cmu_bvh
pairs:
  - {model: OSL, source: lThigh, weight: 1.0}
  - {model: USL, source: lShin, weight: 1.0}
  - {model: FUL, source: lFoot, weight: 1.0}
  - {model: FBL, source: lFoot_end, weight: 0.5}
  - {model: OSR, source: rThigh, weight: 1.0}
  - {model: USR, source: rShin, weight: 1.0}
  - {model: FUR, source: rFoot, weight: 1.0}
  - {model: FBR, source: rFoot_end, weight: 0.5}
  - {model: UBW, source: abdomen, weight: 0.5}
  - {model: OBW, source: chest, weight: 0.5}
  - {model: UHW, source: neck, weight: 0.5}
  - {model: KO, source: head, weight: 1.0}
  - {model: "KO''", source: leftEye, weight: 0.5}
  - {model: "KO'''", source: rightEye, weight: 0.5}
  - {model: SBL, source: lCollar, weight: 0.5}
  - {model: OAL, source: lShldr, weight: 1.0}
  - {model: UAL, source: lForeArm, weight: 1.0}
  - {model: HAL, source: lHand, weight: 1.0}
  - {model: FIL, source: lMid1, weight: 0.5}
  - {model: SBR, source: rCollar, weight: 0.5}
  - {model: OAR, source: rShldr, weight: 1.0}
  - {model: UAR, source: rForeArm, weight: 1.0}
  - {model: HAR, source: rHand, weight: 1.0}
  - {model: FIR, source: rMid1, weight: 0.5}
