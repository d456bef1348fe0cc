"""The ``sam3d_body`` observer: frame-wise SAM 3D Body outputs saved to disk.

SAM 3D Body returns one dict per detected person (``reference/formats.md`` §2). Two
on-disk layouts are read, frame order = the frame number in the file name:

- one ``.npz`` per frame holding one person's dict as its members (``np.savez(f, **d)``,
  as the MHR repository's samples are saved);
- the SAM-Body4D layout: ``[mhr_params/]<frame>_data.npz`` whose one member ``data`` is
  the pickled list of per-person dicts (``None`` for a frame with nobody), optionally
  with ``<frame>_id.npz`` holding the SAM3 object ids. Reading it needs
  ``observer.allow_pickle=true`` (see :mod:`retarget_framework.safe_load`).

Units and frames: ``pred_keypoints_3d`` and ``pred_joint_coords`` are metres in OpenCV
camera axes *without* the translation; adding ``pred_cam_t`` gives camera coordinates
(SAM 3D Body already flipped MHR's Y-up, Z-forward-of-the-body frame by diag(1, -1, -1)).
``pred_keypoints_2d`` are full-image pixels, the projection of those points with
``focal_length`` and the principal point at the image centre.

The observations: ``body_2d``/``hand_2d`` (MHR70 → project layouts, confidence 1: the
model gives none), ``init_body_3d``/``init_hand_3d`` in camera coordinates, and
``init_params`` with the SAM 3D Body keys verbatim (``mhr_model_params`` (T, 204),
``shape_params``, ``scale_params``, ``body_pose_params``, ``hand_pose_params``,
``global_rot``, ``expr_params``) plus ``cam_t`` (T, 3) [m], ``joint_coords_camera``
(T, 127, 3) [m] and ``focal_length`` (T,) [px] when present. Frames without the person
are invalid, with NaN coordinates and zero confidence.

One module per job: :mod:`.reader` (finding, reading and checking the per-frame files),
:mod:`.camera` (the intrinsics from the config or the files, and the reprojection check),
:mod:`.keypoints` (the MHR70 2D keypoints in the project's layouts) and :mod:`.observer`
(the config schema, the registration entry and the observer).
"""
