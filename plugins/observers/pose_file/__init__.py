"""The ``pose_file`` observer: pose-format ``.pose`` files of the sign-language-processing
ecosystem (read with the ``pose-format`` package).

Layouts, recognised by their component names (points are mapped by name, see
:mod:`~retarget_plugins.observers.mediapipe_layout`):

- **MediaPipe Holistic** ("MP-v0.2"): ``POSE_LANDMARKS`` 33, ``FACE_LANDMARKS``,
  ``LEFT_HAND_LANDMARKS`` / ``RIGHT_HAND_LANDMARKS`` 21, ``POSE_WORLD_LANDMARKS`` 33;
- the **reduced** Holistic layout of older files (``POSE_LANDMARKS`` 8, face 128, hands;
  no world landmarks);
- **OpenPose** exports (``pose_keypoints_2d`` BODY_25, ``face_keypoints_2d`` 70,
  ``hand_left_keypoints_2d`` / ``hand_right_keypoints_2d``; XYC only);
- **COCO-WholeBody** from MMPose (``BODY`` 23, ``FACE`` 68, ``LEFT_HAND`` / ``RIGHT_HAND``
  21; XYC only).

Image components are in pixels. The world landmarks of Holistic files were multiplied by
the image width (x) and height (y) on export; the reader detects that (no human is
metres wide) and divides them back. With world landmarks the body is placed in the camera
as in the ``video`` observer (root translation that best reprojects them). Layouts
without them are **lifted from 2D** (:mod:`~retarget_plugins.observers.lift2d`: known
segment lengths, the default camera, pose priors and temporal continuity) into the same
frame-wise 3D initialisation, so every reconstruction runs on them.

Hands are assigned to the person's wrists by geometry like the video observer's; the
file's left/right labels decide only in frames without a body. A hand is present where
at least :data:`.reader.MIN_HAND_POINTS` of its points are unmasked with a mean
confidence of at least :data:`.reader.MIN_HAND_CONFIDENCE` (MMPose never masks a point:
an unseen hand comes with confidences near 0); its 2D confidences are the file's.
Wrist-local 3D hands: where the layout has MediaPipe's relative depth (Holistic, full or
reduced), each landmark is back-projected along its pixel's ray to the wrist's depth plus
its relative depth (x scale, converted to metres at the wrist's depth); XYC layouts lift
the hand from its 2D with the rig's average hand
(:func:`~retarget_plugins.observers.lift2d.hands.lift_hands`).

One module per job: :mod:`.reader` (reading and checking a ``.pose`` file),
:mod:`.observations` (a read file to :class:`~retarget_framework.types.Observations`:
hand sides, placement or lift, wrist-local hands, notes, turning a rotated recording
upright) and :mod:`.observer` (the config schema, the registration entry and the
observer).
"""
