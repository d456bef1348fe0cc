"""Frame-wise 3D from 2D keypoints alone: the initialisation of 2D-only pose files.

COCO-WholeBody (MMPose), OpenPose and the reduced Holistic layouts carry pixels and
confidences, no depth. The reconstructions need a frame-wise 3D estimate to start from
(``Observations.init_body_3d`` / ``init_hand_3d`` / ``hand_local_3d``); this package lifts
one from the 2D keypoints with the human model's shape and pose priors and the camera
(the default focal rule of the observers,
:func:`~retarget_plugins.observers.video.geometry.default_intrinsics`):

- **Every lifted point lies on its keypoint's ray** (it reprojects exactly); what is
  estimated is its depth. A child keypoint at a segment's length from its placed parent
  has two depths, nearer or farther than the parent (a ray–sphere intersection,
  :func:`.geometry.ray_sphere`), one where the projection is as long as the segment.
- **Known segment lengths** — the rig's average adult (:meth:`RigShape.default`:
  shoulders 0.38 m apart, upper arm 0.30 m, forearm 0.25 m, its hand; hip line 0.50 m
  below the shoulders). Size and depth are one unknown under a pinhole camera (a smaller
  person nearer gives the same image): the shoulder width fixes the depth of every frame
  (10th percentile over a 2 s window of the depth at which the shoulder line would face
  the camera: a person faces it at least now and then), the other lengths are relative.
- **Bone-length consistency across frames**: a segment is at least as long as its
  projection in every frame, so its length is the prior or, where the sequence projects
  it longer (90th percentile), that. Proportions are one per sequence: the person's size
  relative to the prior shoulder width (which scales every depth), the arms' and the
  torso's length relative to it, each searched on a grid and costing
  ``(log ratio / 8 %)²`` against the prior, chosen by how probable they make the whole
  sequence (its frames' pose priors below) — e.g. a clip whose hands look too large for
  the shoulders' depth is a person with narrow shoulders standing nearer.
- **Each segment's depth** is the most probable one on each side of its parent's depth
  (:func:`.geometry.segment_candidates`): the segment's length about the sequence's (a few % for
  where a keypoint sits on a joint, plus keypoint noise) times a pose prior. Where the
  length cannot tell — a segment nearly perpendicular to its ray, whose out-of-plane
  angle is the acos of a length ratio near 1, so that 5 % of length error is 18° — the
  prior decides instead of the noise.
- **Pose priors** (in the lifted torso's axes): the torso's yaw near facing the camera,
  its lean toward the camera (15°: cameras film signers from about head height; the
  lean of a torso within ~20° of the image plane is not observable from its length),
  upper arms and forearms reaching forward, elbows and wrists not behind the frontal
  plane, the elbow bending forward and within its range, **hands outside the body** (in
  front of the chest and the face), and each **hand's apparent size**: an average hand
  that large lies at a known depth (:func:`.hands.hand_size_depth`), which the wrist should be
  near.
- **The two candidates of every segment are chosen over time** by a Viterbi pass
  (:func:`.viterbi.viterbi`) over each chain's combinations — the shoulders' yaw sign with the
  nose (the head faces where the chest does), the hips' lean, per arm the elbow's and the
  wrist's, per hand the palm's tilt and every finger's three segments: switching costs
  the squared jump of the points (:data:`.body.MOVE_SIGMA_M_S`), nothing where the two
  candidates meet (a segment crossing the image plane).
- **Hands**: the rigid palm of the rig's hand (wrist, thumb base, four knuckles) is
  posed by perspective-n-point on its six keypoints with the wrist on its ray at the
  body wrist's depth (a planar shape seen nearly in weak perspective has two poses
  mirrored in tilt: both are refined by Gauss-Newton and the priors choose: reprojection,
  the wrist's range about the lifted forearm, continuity); the fingers are chained from
  the knuckles like the arms, with flexion toward the palm within each joint's range. A
  hand without a body wrist takes its depth from its own size.

Assumptions and where it fails:

- the person is roughly upright (the image not rotated), faces the camera at least once
  every ~2 s, and the camera is about level with the chest or above it; a torso turned
  *throughout* a clip reads as facing it (narrower shoulders, nearer), its yaw lost; a
  person leaning away from the camera or lying down is lifted leaning toward it;
- proportions differ between people: a segment within ~20° of the image plane has its
  out-of-plane angle from the priors, not the image; arms reaching straight at the
  camera are well determined, arms hanging at the sides are not;
- the priors pick the common branch (elbows and hands in front, fingers flexing toward
  the palm): a hand behind the back or a hyperextended finger is lifted mirrored;
- arm keypoints missing for a while are bridged in time, and an arm never seen hangs
  relaxed; frames without both shoulders have no body (NaN); a hand needs its six palm
  points; hips are NaN where unseen;
- how close the lift comes, on the demo's true motion projected through its camera and
  on the real football clip (MMPose 2D) against the same clip's MediaPipe world
  landmarks, is measured in the README (the pose-file section); the tests bound it.

The lift belongs to the observers, not to a human model: it turns 2D evidence into the
frame-wise 3D estimate any 3D-capable source would give, independent of the ``human=``
choice, so the ``framewise`` and ``late_fusion`` baselines (which use no human model) run
on it too. Its anthropometric prior is the rig's average adult.

One module per job: :mod:`.geometry` (rays, ray-sphere roots, a segment's candidate
depths), :mod:`.viterbi` (the choice of candidates over time), :mod:`.lengths` (segment
length uncertainty and bone-length consistency), :mod:`.arms` (the arms' candidates and
priors), :mod:`.body` (the body lift), :mod:`.palm` (the rigid palm's pose) and
:mod:`.hands` (the hand lift).
"""
