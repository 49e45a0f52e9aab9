"""pycocotools' ``mask`` API on psg4d's RLE code.

Drop-in for ``pycocotools.mask``: the same functions and arguments, the
same results (``counts`` bytes, ``uint32`` areas, ``float64`` boxes and IoUs
bit for bit, ``list`` in gives ``list`` out, one dict in gives one out)::

    import psg4d.mask as mask_util   # instead of: import pycocotools.mask as mask_util

Masks are Fortran-ordered ``uint8`` (or ``bool``) arrays of shape ``h x w``
or ``h x w x n``. Where pycocotools would read malformed ``counts`` as
garbage, these functions raise ``psg4d.Psg4dValueError``.
"""

from ._psg4d import mask as _m

encode = _m.encode
decode = _m.decode
area = _m.area
toBbox = _m.toBbox
iou = _m.iou
merge = _m.merge
frPyObjects = _m.frPyObjects

__all__ = ["encode", "decode", "area", "toBbox", "iou", "merge", "frPyObjects"]
