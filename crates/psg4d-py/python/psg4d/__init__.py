"""psg4d from Python: the Rust toolkit for 4D panoptic scene graphs.

- ``psg4d.mask``: pycocotools' ``mask`` API (``encode``, ``decode``, ``area``,
  ``toBbox``, ``iou``, ``merge``, ``frPyObjects``), same signatures, same bytes.
- ``psg4d.eval(gt, pred, protocol="psg4d", k=None)``: the report of
  ``psg4d eval --json`` as Python dicts and lists.
- ``psg4d.Dataset(path)``: any supported layout; ``ds[i]`` is a ``Video``,
  ``video.frame(t)`` a dict of numpy arrays.
- ``psg4d.simulate(preset, videos, frames, size, seed, out, layout="native")``:
  ``psg4d simulate`` as a function.
"""

from ._errors import Psg4dError, Psg4dOSError, Psg4dValueError
from ._psg4d import Dataset, Video, __version__, eval, simulate
from . import mask

__all__ = [
    "Dataset",
    "Video",
    "eval",
    "simulate",
    "mask",
    "Psg4dError",
    "Psg4dValueError",
    "Psg4dOSError",
    "__version__",
]
