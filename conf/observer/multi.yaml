# observer=multi: several observation sources of one video merged by frame index (list them
# under observer.sources). Fields come from the MultiObserverConfig schema (base_multi):
# sources, align, sequence, fps, image_size, focal_px, allow_pickle.
defaults:
  - base_multi
  - _self_
