# Sampling strategies of the pose tracker (thesis ch. 4).
#
# `partitions` names groups of reduced pose parameters (fnmatch patterns over the names of the
# d.o.f. set, e.g. "OSL.*"; patterns that match nothing in the active set are ignored, so one
# file serves several d.o.f. sets).  A partition list item may join partitions with "+".
#
# A preset is a list of `stages`, run in order every frame:
#   - an annealing stage: {params, layers, particles, [estimates]} is an annealed particle filter
#     (Alg 4.4) over the parameters `params` ("all" = the whole state).  `estimates` (default:
#     `params`) are the parameters counted as estimated afterwards: later stages render only the
#     body parts whose pose those parameters fix (partial renders, thesis 4.4.2).
#     layers/particles may be "auto": eqs 4.40-4.41, M = floor(2 sqrt(d)), N = 20 d / bf (>= 20),
#     or "auto x F" for F times that.  `std` (default 1): the first layer's diffusion std in
#     units of the motion model's sigma.
#   - a `sequence` stage: {sequence: [p1, p2, ...], layers, particles} runs one annealing stage
#     per partition in turn (PS with layers = 1, IHS with more).
#   - a `branches` stage: {branches: [[...], [...]], layers, particles}: parallel partitioning
#     schemes (thesis 4.5.2); every branch is a sequence over the same parameters, particles are
#     split between the branches (bf = number of branches), and the final sets are merged and
#     re-weighted together.
# Preset keys besides `stages`:
#   diffusion: constant | variance | covariance  (4.4.1, 4.4.1.1; VSD / CSD)
#   final_std_ratio: r, the diffusion std of a stage's last layer relative to its first (4.42)
#   beta: exponent of eq 4.29 on the relative weights (4.27) in every layer
#   adaptive: adaptive sample sets (eqs 4.42-4.46) for every annealing stage
#   estimate: best | mean  (the best particle, or the weighted mean of the final set)
#   jumps: {pairs: [[upper, lower], ...], fraction: q, size: a}  swivel jumps (ours, not the
#     thesis's): in the first layer of every annealing stage that diffuses both parameters of
#     a pair (an upper limb's torsion and the lower limb's), a share q of the particles turns
#     one such pair by +a and -a rad (either sign): a straight limb keeps its shape and its
#     hand or foot, a bent one swings about the upper limb's axis
#   sigma: {partition: factor, ...}  the motion model's sigma (eq 4.19) of a partition's
#     parameters times the factor, in every stage and search (ours; overlapping partitions'
#     factors multiply)
#   recover: {ratio: r, window: w, std: f}  a second search of poorly fitting frames (ours): where
#     an uninformed frame's estimate has a relative shape error e_s / COUNT(I_F) above r (>= 1;
#     0 = off) times the median of the last w frames, the whole strategy runs once more on the
#     frame from the set it ended with, every diffusion std times f (default 50 frames, 2), and
#     the better fitting estimate stays (stats.csv flags: retried, recovered); `residual: A`
#     (pixels, 0 = off) searches a frame again also where its estimate leaves a mismatch at
#     least `width` px thick (default 5) in some camera - foreground it leaves uncovered, or
#     model outside the foreground, opened by a width px disc: the outline's thin seams of a
#     good fit vanish, a lost limb stays - more than A pixels larger than the smallest such
#     mismatch of the last w uninformed frames (what every frame leaves: nothing on clean
#     masks, shadows or a ghost of the subject on real footage); in pixels of the images;
#     `spread: k` (default 0) adds k times the excess of those frames' median mismatch over
#     the smallest (noisy masks, whose mismatch varies from frame to frame);
#     `refine: n` (default 0) then runs the whole strategy up to n more times on such a frame,
#     at its own diffusion from the better set, each run kept while it fits better (stats.csv
#     flag: refined): a fast frame's search stops short of the fit, and the frames after it
#     start from there
#   proposals: {limbs: [[upper, lower], ...], draws: n, keep: k, lower_draws: m, render: r,
#     share: q, probes: p, tolerance: t, separate: s}  limb proposals from the silhouettes for the
#     second search (ours, needs `recover`): per limb, n draws of the `upper` partition's
#     parameters within the joint limits (the rest of the body at the estimate) are ranked by how
#     many points of the upper segment's axis fall on the foreground in every camera (twice on
#     foreground the rest of the body leaves uncovered; with p > 0, plus the best of p draws of
#     the `lower` partition for it, ranked as below: an upper arm in front of the torso scores
#     alike everywhere), the best k draw the `lower` partition m times each, ranked by the lower
#     segments' points, and the best r are rendered; where the best of them fits better than the
#     estimate (or worse by at most the share t of its shape error), a share q of the particles
#     takes its limb before the second search (stats.csv flag: proposed); with `separate: true`
#     the second search runs from the set without them and then once more from the set that
#     took them, and the better fitting estimate stays.  Defaults 3000, 30, 150, 64, 0.3, 0, 0, false

# Coupled spine parameters (LS, US, HS) and, for the uncoupled `full` set, the joints they
# couple (LS: ULW, OLW; US: UBW, OBW, UHW; HS: OHW, KO) and the chest BRK.
partitions:
  torso: ["BEC.*", "LS.*", "US.*", "ULW.*", "OLW.*", "UBW.*", "OBW.*", "UHW.*", "BRK.*"]
  pelvis_lower_torso: ["BEC.*", "LS.*", "ULW.*", "OLW.*"]
  upper_torso: ["US.*", "UBW.*", "OBW.*", "UHW.*", "BRK.*"]
  head: ["HS.*", "OHW.*", "KO.*", "SEH.*"]
  spine: ["LS.*", "US.*", "ULW.*", "OLW.*", "UBW.*", "OBW.*", "UHW.*", "BRK.*"]
  neck: ["HS.*", "OHW.*", "KO.*"]
  thigh_L: ["OSL.rn", "OSL.rb"]
  shank_L: ["OSL.rt", "USL.*", "FUL.*", "FBL.*"]
  thigh_R: ["OSR.rn", "OSR.rb"]
  shank_R: ["OSR.rt", "USR.*", "FUR.*", "FBR.*"]
  upper_arm_L: ["SBL.*", "OAL.rn", "OAL.rb"]
  forearm_L: ["OAL.rt", "UAL.*", "HAL.*", "FIL.*"]
  upper_arm_R: ["SBR.*", "OAR.rn", "OAR.rb"]
  forearm_R: ["OAR.rt", "UAR.*", "HAR.*", "FIR.*"]

presets:
  sir:
    description: sampling importance resampling (Alg 4.3), one layer over the full state
    diffusion: constant
    stages:
      - {params: all, layers: 1, particles: 10000}

  apf:
    description: annealed particle filter (Alg 4.4), 20 layers x 500 particles
    diffusion: constant
    stages:
      - {params: all, layers: 20, particles: 500}

  apf_vsd:
    description: APF with variance-scaled diffusion, 20 layers x 500 particles
    diffusion: variance
    stages:
      - {params: all, layers: 20, particles: 500}

  apf_csd:
    description: APF with covariance-scaled diffusion (4.4.1.1), 20 layers x 500 particles
    diffusion: covariance
    stages:
      - {params: all, layers: 20, particles: 500}

  ps:
    description: partitioned sampling (4.4.2), 11 partitions x 900 particles, one layer each
    stages:
      - sequence: [pelvis_lower_torso, upper_torso, thigh_L, shank_L, thigh_R, shank_R,
                   upper_arm_L, forearm_L, upper_arm_R, forearm_R, head]
        layers: 1
        particles: 900

  ihs:
    description: iterative hierarchical sampling (4.5.1, Fig 4.20) - torso with thighs annealed
      over 10 layers x 600 particles, then 9 limb partitions of 2 layers x 200 particles
    stages:
      - {params: [torso, thigh_L, thigh_R], layers: 10, particles: 600}
      - sequence: [shank_L, shank_R, upper_arm_L, forearm_L, upper_arm_R, forearm_R, head]
        layers: 2
        particles: 200

  bihs:
    description: branched iterative hierarchical sampling (4.5.2, Fig 4.14) at about the
      thesis's setting (10 layers x 800 particles, then 5 partitioning schemes for the legs and
      5 for arms and head), with two measured departures from the thesis - the first APF leaves
      out shanks and forearms (27 of 41 d.o.f.), and the limb partitions get twice the particles
      of eq 4.40 and start diffusing at 1.5 sigma; each lowered the joint errors on CMU scenes
      (see the README); the estimate is the weighted mean of the final set
    estimate: mean
    stages:
      - &first {params: [torso, thigh_L, thigh_R, upper_arm_L, upper_arm_R, head], estimates: [torso],
                layers: 10, particles: 800}
      - &legs
        branches:
          - [thigh_L, shank_L, thigh_R, shank_R]
          - [thigh_R, shank_R, thigh_L, shank_L]
          - [thigh_L+thigh_R, shank_L+shank_R]
          - [thigh_L+shank_L, thigh_R+shank_R]
          - [thigh_R+shank_R, thigh_L+shank_L]
        layers: auto
        particles: auto x2
        std: 1.5
      - &arms
        branches:
          - [head, upper_arm_L, forearm_L, upper_arm_R, forearm_R]
          - [head, upper_arm_R, forearm_R, upper_arm_L, forearm_L]
          - [upper_arm_L+upper_arm_R, forearm_L+forearm_R, head]
          - [upper_arm_L+forearm_L, upper_arm_R+forearm_R, head]
          - [head+upper_arm_L+upper_arm_R, forearm_L+forearm_R]
        layers: auto
        particles: auto x2
        std: 1.5

  bihs_swivel:
    description: bihs with swivel jumps - in the first layer of every limb stage a tenth of the
      particles turns an upper arm's or thigh's torsion by +-90 degrees and the forearm's or
      shank's by the opposite angle (a straight limb's bending plane, which silhouettes barely
      show, drifts; the jumps keep the true plane within reach when the limb bends again);
      on the whole CMU sessions 0.6 mm lower mean error than bihs, as many runs within the
      robustness target (see the README)
    estimate: mean
    jumps: {pairs: [[OAL.rt, UAL.rt], [OAR.rt, UAR.rt], [OSL.rt, USL.rt], [OSR.rt, USR.rt]],
            fraction: 0.1, size: 1.5708}
    stages:
      - *first
      - *legs
      - *arms

  bihs_robust: &robust
    description: the default of `torchmocap track` until stop 28 (now bihs_csd, this with
      covariance-scaled diffusion) - bihs with the swivel jumps of bihs_swivel, a
      final pass over the whole state (an APF of 3 layers x 300 particles from 0.3 sigma, which
      refines torso and limbs together after the partitioned stages fixed them one by one), and
      a second search of poorly fitting uninformed frames (a relative shape error above 1.3 x the
      median of the last 50 frames, or a mismatch at least 5 px thick in some camera 40 px larger
      than the least of the last 50 frames'; at 2 x the diffusion std) that starts from limbs
      found in the silhouettes (proposals; an arm left behind by a fast swing is too far for the
      diffusion), with twice the motion model's sigma for the spine and neck (kicks bend them 3-5
      sigma in a frame); see the README for its figures on the whole CMU sessions and the CMU
      kicks
    estimate: mean
    jumps: {pairs: [[OAL.rt, UAL.rt], [OAR.rt, UAR.rt], [OSL.rt, USL.rt], [OSR.rt, USR.rt]],
            fraction: 0.1, size: 1.5708}
    recover: &robust_recover {ratio: 1.3, window: 50, std: 2.0, residual: 40, width: 5}
    sigma: {spine: 2, neck: 2}
    proposals: &robust_proposals {limbs: [[upper_arm_L, forearm_L], [upper_arm_R, forearm_R],
                                          [thigh_L, shank_L], [thigh_R, shank_R]]}
    stages:
      - *first
      - *legs
      - *arms
      - {params: all, layers: 3, particles: 300, std: 0.3}

  bihs_refine:
    <<: *robust
    description: bihs_robust with every frame it searches again refined by one more run of the
      whole strategy at its own diffusion, kept where it fits better (recover.refine); lower
      mean joint errors than bihs_robust on the CMU sessions and kicks at up to a third more
      evaluations per frame, but no fewer frames over 100 mm (see the README)
    recover: {<<: *robust_recover, refine: 1}

  bihs_csd: &csd
    <<: *robust
    description: the default of `torchmocap track` - bihs_robust with covariance-scaled
      diffusion (4.4.1.1) after every stage's first layer, and limb proposals whose upper
      segments are ranked with 8 probes of the lower ones each and taken where they fit up to
      5 % worse than the estimate (an arm in front of the torso); lower mean joint errors than
      bihs_robust on the CMU kicks, the whole sessions, the 8 CMU clips and the demo scene at
      about as many evaluations per frame, more frames within 100 mm on the kicks and the
      sessions and about as many elsewhere (see the README); on real footage bihs does better.
      Its thick-mismatch test allows for the spread of the recent frames' mismatch
      (recover.spread 1), so that noisy masks, whose blobs come and go, no longer send every
      frame to the second search; clean masks mostly leave none, and their tracks change little
      (on the whole CMU sessions the test decided otherwise in 10 of 7,323 frames).  Since stop
      35 a frame searched again is refined by one more run of the strategy where that fits
      better (recover.refine 1); fewer frames over 100 mm on the CMU kicks (99 of 3,660 against
      132), lower mean errors on the kicks, the sessions, the clips, the demo and the noisy
      realism scene (there with larger per-frame maxima), at a fifth to a half more
      evaluations per frame (see the README).  Since stop 36 a frame with a limb proposal is
      searched twice, from the set without it and from the set with the proposed limb in every
      particle (proposals.separate, share 1), the better fitting estimate kept; 77 of the CMU
      kicks' 3,660 frames over 100 mm instead of 99, about as good elsewhere (see the README)
    diffusion: covariance
    recover: &csd_recover {<<: *robust_recover, spread: 1, refine: 1}
    proposals: {<<: *robust_proposals, probes: 8, tolerance: 0.05, share: 1.0, separate: true}

  bihs_thorough:
    <<: *csd
    description: bihs_csd without the refinement (recover.refine 0) searching again every frame
      that fits worse than the median of the last 50 (recover.ratio 1 instead of 1.3), about
      three in four frames of the CMU kicks instead of two in five; as many of the kicks' frames
      over 100 mm as stop 35's bihs_csd (98 against 99; bihs_csd since stop 36 has 77) at somewhat
      fewer evaluations, but a slower median frame, fewer runs within 99 % and a higher mean
      error (see the README); its limb proposals seed the one second search (bihs_csd before
      stop 36), as measured
    recover: {<<: *csd_recover, ratio: 1.0, refine: 0}
    proposals: {<<: *robust_proposals, probes: 8, tolerance: 0.05}

  bihs_thesis:
    description: BIHS exactly as Fig 4.14 - the first APF over the full state, eqs 4.40-4.41
      for the limb partitions
    stages:
      - {params: all, estimates: [torso], layers: 10, particles: 800}
      - {<<: *legs, particles: auto, std: 1}
      - {<<: *arms, particles: auto, std: 1}

  bihs_adaptive:
    description: BIHS with adaptive sample sets (4.5.3, eqs 4.42-4.46) and covariance-scaled
      diffusion
    adaptive: true
    diffusion: covariance
    stages:
      - *first
      - *legs
      - *arms

  bihs_fast:
    description: BIHS with a quarter of the first APF's particles (10 layers x 200), about half
      the evaluations of bihs
    stages:
      - {params: [torso, thigh_L, thigh_R, upper_arm_L, upper_arm_R, head], estimates: [torso],
         layers: 10, particles: 200}
      - *legs
      - *arms
