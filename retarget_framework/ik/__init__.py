"""The frame-wise IK every solver shares: its options (:mod:`.config`), the four-stage
schedule (:mod:`.schedule`), the start library (:mod:`.starts`), the per-frame template
(:mod:`.frame_solver`), the chunked worker pool (:mod:`.parallel`) and the background
kernel warm-up (:mod:`.warm_up`)."""
