"""Live tensor memory of a piece of code, measured at the dispatcher.

:class:`LiveTensorMemory` sees every tensor that an operator returns while it is active, counts the
bytes of each new storage once, and uncounts them when the storage is freed (a weak reference on
the storage: a tensor that autograd saved for backward stays counted until the graph releases it).
``peak`` is then the largest amount of tensor memory allocated inside the block and alive at the
same time: activations kept for backward, temporaries, gradients created by ``backward()``. It is
what a caching GPU allocator's ``max_memory_allocated`` reports for the same step, without the
allocator's rounding and fragmentation, and it works on any device, the CPU included.
Storages that existed before the block (parameters, inputs) are not counted, nor are the views an
operator returns of its inputs (a transposed weight shares the weight's memory).
"""

from __future__ import annotations

import weakref

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten


class LiveTensorMemory(TorchDispatchMode):
    """``with LiveTensorMemory() as m: ...`` then ``m.peak`` / ``m.current`` (bytes)."""

    def __init__(self) -> None:
        super().__init__()
        self.current = 0
        self.peak = 0
        self._sizes: dict[int, int] = {}

    def _free(self, key: int) -> None:
        self.current -= self._sizes.pop(key, 0)

    def _track(self, t: torch.Tensor, inputs: set[int]) -> None:
        storage = t.untyped_storage()
        key = storage._cdata
        if key in self._sizes or key in inputs:  # a view of an input (a parameter's .t(), say): no new memory
            return
        size = storage.nbytes()
        if size == 0:
            return
        self._sizes[key] = size
        self.current += size
        self.peak = max(self.peak, self.current)
        weakref.finalize(storage, self._free, key)

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        inputs = {
            t.untyped_storage()._cdata
            for t in tree_flatten((args, kwargs))[0]
            if isinstance(t, torch.Tensor) and t.device.type != "meta"
        }
        out = func(*args, **kwargs)
        for t in tree_flatten(out)[0]:
            if isinstance(t, torch.Tensor) and t.device.type != "meta":
                self._track(t, inputs)
        return out
