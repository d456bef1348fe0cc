"""The ``mocap`` observer: 3D joint sequences (arrays in named layouts, BVH) as input, with
their truth.

One module per job: :mod:`.layouts` (joint orders and the map into the product's
landmarks), :mod:`.readers` and :mod:`.bvh` (files into named joints), :mod:`.normalise`
(units, up axis, facing, and the checks on the data), :mod:`.camera` (the virtual
camera) and :mod:`.observer` (the observer, its two modes and its config).
"""
