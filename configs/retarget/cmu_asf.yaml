# Joint correspondence: CMU ASF/AMC skeleton (bone names of the CMU database) -> our model.
# A source name is the END point of that ASF bone (the start of its child), e.g. the end of
# lfemur is the knee.  Weights scale the squared residual in the fit.
# Not used: the CMU "head" bone ends mid-skull (neither our skull top KO' nor an eye), and
# the CMU skeleton has no sternoclavicular joint (our SBL/SBR); lthumb/lfingers are too short
# and noisy to place our fingertips.
source: cmu_asf
pairs:
  - {model: OSL, source: lhipjoint, weight: 1.0}
  - {model: USL, source: lfemur, weight: 1.0}
  - {model: FUL, source: ltibia, weight: 1.0}
  - {model: FBL, source: lfoot, weight: 1.0}
  - {model: OSR, source: rhipjoint, weight: 1.0}
  - {model: USR, source: rfemur, weight: 1.0}
  - {model: FUR, source: rtibia, weight: 1.0}
  - {model: FBR, source: rfoot, weight: 1.0}
  - {model: UBW, source: lowerback, weight: 0.5}
  - {model: OBW, source: upperback, weight: 0.5}
  - {model: UHW, source: thorax, weight: 0.5}
  - {model: OHW, source: lowerneck, weight: 0.5}
  - {model: KO, source: upperneck, weight: 1.0}
  - {model: OAL, source: lclavicle, weight: 1.0}
  - {model: UAL, source: lhumerus, weight: 1.0}
  - {model: HAL, source: lwrist, weight: 1.0}
  - {model: FIL, source: lhand, weight: 0.5}
  - {model: OAR, source: rclavicle, weight: 1.0}
  - {model: UAR, source: rhumerus, weight: 1.0}
  - {model: HAR, source: rwrist, weight: 1.0}
  - {model: FIR, source: rhand, weight: 0.5}
