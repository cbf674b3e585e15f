# Joint correspondence: Pose2Sim's markerless keypoints in a TRC file (HALPE_26 / Body_25-style
# names: RHip, RKnee, RAnkle, RBigToe, RSmallToe, RHeel, L..., Neck, Head, Nose, RShoulder,
# RElbow, RWrist, L...) -> our model.  Keypoints of 2-D detectors lie near, not at, anatomical
# joint centres; the shoulders especially sit higher and wider than our glenohumeral joints,
# so they weigh less.  "Head" is the top of the head (our KO', skull top).
# Not used: RSmallToe/LSmallToe and the heels (our feet have no such points), Nose.
source: pose2sim
pairs:
  - {model: OSL, source: LHip, weight: 1.0}
  - {model: USL, source: LKnee, weight: 1.0}
  - {model: FUL, source: LAnkle, weight: 1.0}
  - {model: "FBL'", source: LBigToe, weight: 0.5}
  - {model: OSR, source: RHip, weight: 1.0}
  - {model: USR, source: RKnee, weight: 1.0}
  - {model: FUR, source: RAnkle, weight: 1.0}
  - {model: "FBR'", source: RBigToe, weight: 0.5}
  - {model: UHW, source: Neck, weight: 0.5}
  - {model: "KO'", source: Head, weight: 0.5}
  - {model: OAL, source: LShoulder, weight: 0.5}
  - {model: UAL, source: LElbow, weight: 1.0}
  - {model: HAL, source: LWrist, weight: 1.0}
  - {model: OAR, source: RShoulder, weight: 0.5}
  - {model: UAR, source: RElbow, weight: 1.0}
  - {model: HAR, source: RWrist, weight: 1.0}
