"""Copies of a running model: what a planning policy simulates ahead on (``RMFSModel.snapshot``).

A :class:`Snapshot` is one pickle of a model taken in the middle of a tick, at a decision epoch. Every
:meth:`Snapshot.restore` gives an independent copy that continues exactly as the model would (the same
random stream, the same robots, tasks, tickets and messages), run by another policy: the rollout planner
(:mod:`policies.rollout`) restores one copy per candidate decision, answers the epoch with it and lets
its base policy finish the cycle.

What the copies share with the model instead of copying (all read only during a run): the layout with
its cached distance fields (and the memory views on them), the validated config, and plain functions
(module-level reporters; closures only over immutable values and such functions). A closure over
anything else would tie a copy to the model it came from, so it is refused (``TypeError`` naming it).
The inspection histories (the bus's message history, the picking agent's decision records) start empty
in a copy: nothing in a run reads them. The grid's cells are pickled through one class token, so that a
copy's cells share one new cell class (Mesa 3.3 would make one per cell).
"""

from __future__ import annotations

import copyreg
import io
import pickle
import types
from collections import deque
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rmfs_agents.world import Warehouse

#: Values a shareable closure may hold: immutable atoms.
_IMMUTABLE = (str, int, float, bool, type(None), tuple, frozenset)


def _shareable(fn: types.FunctionType) -> bool:
    """Whether copies may share a function: no closure, or one over immutable values and such functions."""
    return all(
        isinstance(c, _IMMUTABLE) or (isinstance(c, types.FunctionType) and _shareable(c))
        for c in (cell.cell_contents for cell in fn.__closure__ or ())
    )


class _CellClass:
    """The grid's cell class in a pickle: one token for all its cells, unpickled once into one new class.

    Mesa 3.3 pickles each grid cell with its class's base and unpickles it into a class of its own (one
    ``type()`` per cell: about a quarter of a paper-scenario copy's restore time).
    """

    def __init__(self, parent: type) -> None:
        self.parent = parent

    def __reduce__(self) -> tuple:
        return _new_cell_class, (self.parent,)


def _new_cell_class(parent: type) -> type:
    """A grid's dynamic cell class, as Mesa makes it (``mesa.discrete_space.grid.unpickle_gridcell``)."""
    return type("GridCell", (parent,), {"_mesa_properties": set()})


def _restore_cell(klass: type, fields: tuple) -> Any:
    """One grid cell of class ``klass``, from its ``__getstate__`` (as Mesa's ``unpickle_gridcell``)."""
    instance = klass((0, 0))  # a default coordinate, overwritten next
    for k, v in fields[1].items():
        if k != "__dict__":
            setattr(instance, k, v)
    return instance


class _Pickler(pickle.Pickler):
    """Pickles a model, replacing the shared objects and the inspection histories by references."""

    def __init__(
        self, buf: io.BytesIO, shared: dict[int, Any], emptied: set[int], cell_class: type | None = None
    ) -> None:
        super().__init__(buf, protocol=pickle.HIGHEST_PROTOCOL)
        self.shared = shared  # id -> the object (kept alive here)
        self.emptied = emptied
        if cell_class is not None:  # every cell of the grid through one class token
            token = _CellClass(cell_class.__bases__[0])
            self.dispatch_table = {
                **copyreg.dispatch_table,
                cell_class: lambda cell: (_restore_cell, (token, cell.__getstate__())),
            }

    def persistent_id(self, obj: Any) -> Any:
        key = id(obj)
        if key in self.emptied:
            return ("empty", obj.maxlen)
        if key in self.shared:
            return ("shared", key)
        if isinstance(obj, memoryview):  # a view on a shared distance field
            self.shared[key] = obj
            return ("shared", key)
        if isinstance(obj, types.FunctionType):
            if not _shareable(obj):
                raise TypeError(
                    f"model snapshot: {obj.__qualname__} is a closure over mutable state; a copy of the "
                    "model would call into the original (make it a method)"
                )
            self.shared[key] = obj
            return ("shared", key)
        return None


class _Unpickler(pickle.Unpickler):
    """Restores a pickled model, resolving the shared objects and giving fresh empty histories."""

    def __init__(self, buf: io.BytesIO, shared: dict[int, Any]) -> None:
        super().__init__(buf)
        self.shared = shared

    def persistent_load(self, pid: Any) -> Any:
        kind, value = pid
        if kind == "empty":
            return deque(maxlen=value)
        return self.shared[value]


class Snapshot:
    """One pickle of a model; :meth:`restore` makes an independent copy of it, as often as needed.

    Args:
        model: The model, typically paused at a decision epoch.
        policy: The policy the copies run with (it replaces the model's policy everywhere in them; the
            same object is shared by every copy, so it should keep no state between epochs).
    """

    def __init__(self, model: Warehouse, policy: Any) -> None:
        shared: dict[int, Any] = {id(model.layout): model.layout, id(model.config): model.config}
        shared[id(model.policy)] = policy
        self._shared = shared
        emptied = {id(model.bus._history), id(model.picking.decisions)}
        buf = io.BytesIO()
        _Pickler(buf, shared, emptied, type(model.cells[0]) if model.cells else None).dump(model)
        self._data = buf.getvalue()

    @property
    def nbytes(self) -> int:
        """Size of the pickle in bytes."""
        return len(self._data)

    def restore(self) -> Warehouse:
        """A new, independent copy of the model as it was when the snapshot was taken."""
        return _Unpickler(io.BytesIO(self._data), self._shared).load()
