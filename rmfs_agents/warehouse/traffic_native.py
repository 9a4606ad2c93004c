"""The motion layer's compiled core: :class:`TrafficPlanner` with its tick in C, the same moves.

``pibt.c`` is :meth:`TrafficPlanner.step <rmfs_agents.warehouse.traffic.TrafficPlanner.step>` written in
C line for line: the same PIBT, order of choices, tie-breaks, stale reservations on backtracking and
recursion guard. :class:`NativeTrafficPlanner` keeps the planner's state in numpy arrays that the C code
reads and writes in place, so everything else (goals, holds, the watchdog, the environment agent) runs the
pure-Python planner's own code. ``tests/test_traffic_native.py`` steps both planners side by side over
random warehouses of two generators, dense fleets and faults, and requires every tick to be identical.

The library is built with the system's C compiler (``$CC``, else ``cc``) the first time it is needed, once
per version of the source, into the package folder (``scripts/setup.sh`` does it at set-up) or, where that
is not writable, into ``~/.cache/rmfs-agents``. Without a compiler, or with ``RMFS_PIBT=python`` in the
environment, :func:`make_planner` gives the pure-Python planner: slower, the same moves.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from rmfs_agents.warehouse.layout import Layout
from rmfs_agents.warehouse.traffic import TrafficPlanner

__all__ = ["NativeTrafficPlanner", "build_library", "load_library", "make_planner", "native_available"]

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("pibt.c")
#: ``RMFS_PIBT=python`` chooses the pure-Python planner even where the C one can be built.
ENV_VAR = "RMFS_PIBT"
_FLAGS = ["-O2", "-shared", "-fPIC", "-std=c99"]
#: The C ``Planner`` struct's pointer fields, in order (after ``n``, ``ncells``, ``tick``).
_POINTERS = [
    *("pos", "goal", "next", "occupant", "reserved", "entry", "gx", "gy", "busy", "loaded", "parking"),
    *("priority", "urgent", "field", "cx", "cy", "qnext", "nbr_start", "nbr", "mu_start", "mu"),
    *("ml_start", "ml", "pl_start", "pl", "seeking", "order_tmp", "moved_flag"),
]


class _Struct(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int64), ("ncells", ctypes.c_int64), ("tick", ctypes.c_int64)] + [
        (name, ctypes.c_void_p) for name in _POINTERS
    ]


_LIB: dict[str, Any] = {}


def _library_file(folder: Path) -> Path:
    digest = hashlib.sha256(SOURCE.read_bytes() + " ".join(_FLAGS).encode()).hexdigest()[:12]
    return folder / f"_pibt_{digest}.so"


def build_library() -> Path | None:
    """Compile ``pibt.c`` if no build of this source exists yet; the library's path, or ``None``.

    ``None`` when there is no C compiler or it fails (the reason is logged at debug level).
    """
    folders = (SOURCE.parent, Path.home() / ".cache" / "rmfs-agents")  # the package's, else the user's
    for folder in folders:
        target = _library_file(folder)
        if target.is_file():
            return target
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None:
        log.debug("no C compiler: the pure-Python PIBT planner is used")
        return None
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=folder)
            os.close(fd)
        except OSError:
            continue  # not writable: the next folder
        try:
            out = subprocess.run(
                [cc, *_FLAGS, "-o", tmp, str(SOURCE)], capture_output=True, text=True, timeout=120
            )
            if out.returncode != 0:
                log.debug("building %s failed: %s", SOURCE.name, out.stderr.strip())
                return None
            target = _library_file(folder)
            os.replace(tmp, target)  # atomic: processes that build at once each leave a whole file
            return target
        except (OSError, subprocess.SubprocessError) as exc:
            log.debug("building %s failed: %s", SOURCE.name, exc)
            return None
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return None


def load_library() -> Any:
    """The loaded C step (``pibt_step``), built if needed; ``None`` for the pure-Python planner."""
    if os.environ.get(ENV_VAR, "").strip().lower() == "python":
        return None
    if "step" not in _LIB:
        step = None
        path = build_library()
        if path is not None:
            try:
                step = ctypes.CDLL(str(path)).pibt_step
                step.restype = ctypes.c_int64
                step.argtypes = [ctypes.c_void_p] * 5
            except OSError as exc:
                log.debug("loading %s failed: %s", path, exc)
                step = None
        _LIB["step"] = step
    return _LIB["step"]


def native_available() -> bool:
    """Whether :func:`make_planner` gives the compiled planner here."""
    return load_library() is not None


def make_planner(layout: Layout, cells: list[int]) -> TrafficPlanner:
    """The compiled planner where it can be built (and is not turned off), else the pure-Python one."""
    step = load_library()
    return TrafficPlanner(layout, cells) if step is None else NativeTrafficPlanner(layout, cells)


def _csr(lists: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    start = np.zeros(len(lists) + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(x) for x in lists])
    flat = np.fromiter((c for x in lists for c in x), dtype=np.int64, count=int(start[-1]))
    return start, flat


def _tables(layout: Layout) -> dict[str, np.ndarray]:
    """The layout's move tables as flat arrays (built once per layout and kept on it)."""
    tables = getattr(layout, "_pibt_tables", None)
    if tables is None:
        n, w = layout.n_cells, layout.width
        cells = np.arange(n, dtype=np.int64)
        qnext = np.ascontiguousarray(layout.queue_next, dtype=np.int64)
        tables = {"cx": cells % w, "cy": cells // w, "qnext": qnext}
        for name, lists in (
            ("nbr", layout.neighbors),
            ("mu", layout.moves_unloaded),
            ("ml", layout.moves_loaded),
            ("pl", layout.push_loaded),
        ):
            if max((len(x) for x in lists), default=0) > 5:
                raise ValueError(f"layout: a cell with more than 5 {name} moves (the C planner takes 5)")
            tables[f"{name}_start"], tables[name] = _csr(lists)
        layout._pibt_tables = tables
    return tables


class NativeTrafficPlanner(TrafficPlanner):
    """:class:`TrafficPlanner` whose :meth:`step` runs in C (``pibt.c``) on numpy copies of its state.

    The public state (``pos``, ``occupant``, ``goal``, ``busy``, ``loaded``, ``parking``, ``priority``) is
    held in numpy arrays instead of lists; reading and writing it is the same to the rest of the model.
    """

    def __init__(self, layout: Layout, cells: list[int]) -> None:
        super().__init__(layout, cells)
        n = self.n
        self.pos = np.array(self.pos, dtype=np.int64)
        self.occupant = np.array(self.occupant, dtype=np.int64)
        self.goal = np.array(self.goal, dtype=np.int64)
        self.busy = np.array(self.busy, dtype=np.uint8)
        self.loaded = np.array(self.loaded, dtype=np.uint8)
        self.parking = np.array(self.parking, dtype=np.uint8)
        self.priority = np.array(self.priority, dtype=np.float64)
        self._entry = np.array(self._entry, dtype=np.int64)
        self._reserved = np.array(self._reserved, dtype=np.int64)
        self._next = np.array(self._next, dtype=np.int64)
        self._urgent = np.array(self._urgent, dtype=np.float64)
        self._faddr = np.zeros(n, dtype=np.int64)  # each robot's field address, 0: Manhattan
        self._gx = np.array([g[0] for g in self._gxy], dtype=np.int64)
        self._gy = np.array([g[1] for g in self._gxy], dtype=np.int64)
        self._work = {
            "seeking": np.zeros(n, dtype=np.int64),
            "order_tmp": np.zeros(n, dtype=np.int64),
            "moved_flag": np.zeros(n, dtype=np.int64),
        }
        self._moved = np.zeros(3 * max(n, 1), dtype=np.int64)
        self._waited_buf = np.zeros(max(n, 1), dtype=np.int64)
        self._n_waited = np.zeros(1, dtype=np.int64)
        self._sort_key = np.zeros(max(n, 1), dtype=np.float64)
        self._struct: _Struct | None = None
        self._args: tuple[int, ...] = ()

    def set_goal(self, i: int, goal: int, loaded: bool, parking: bool = False) -> None:  # noqa: D102
        super().set_goal(i, goal, loaded, parking)
        f = self._field[i]
        if f is None:
            self._faddr[i] = 0
            self._gx[i], self._gy[i] = self._gxy[i]
        else:  # the memoryview keeps the field alive (the layout's cache may drop it)
            arr = f.obj
            if arr.dtype != np.int32 or not arr.flags.c_contiguous:  # pragma: no cover - _bfs makes them so
                raise RuntimeError(f"distance field to {goal}: the C planner reads contiguous int32 fields")
            self._faddr[i] = arr.ctypes.data

    def _c_struct(self) -> _Struct:
        """The C view of the state (rebuilt after a copy: addresses change)."""
        t = _tables(self.layout)
        arrays = {
            "pos": self.pos,
            "goal": self.goal,
            "next": self._next,
            "occupant": self.occupant,
            "reserved": self._reserved,
            "entry": self._entry,
            "gx": self._gx,
            "gy": self._gy,
            "busy": self.busy,
            "loaded": self.loaded,
            "parking": self.parking,
            "priority": self.priority,
            "urgent": self._urgent,
            "field": self._faddr,
            **t,
            **self._work,
        }
        for name in _POINTERS:
            a = arrays[name]
            if not a.flags.c_contiguous:  # pragma: no cover - every array here is made contiguous
                raise RuntimeError(f"planner array {name} is not contiguous")
        self._keep = arrays  # the struct holds raw addresses: keep what they point to
        st = _Struct(self.n, self._ncells, self._tick, *(arrays[name].ctypes.data for name in _POINTERS))
        self._args = (
            ctypes.addressof(st),
            self._moved.ctypes.data,
            self._waited_buf.ctypes.data,
            self._n_waited.ctypes.data,
            self._sort_key.ctypes.data,
        )
        return st

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_struct"] = None
        state.pop("_keep", None)
        state.pop("_args", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        for i, f in enumerate(self._field):  # a copy's fields live at new addresses
            self._faddr[i] = 0 if f is None else f.obj.ctypes.data

    def step(self) -> list[tuple[int, int, int]]:
        """Plan and apply one joint move in C; returns ``(robot, from_cell, to_cell)`` of every move."""
        step = _LIB.get("step") or load_library()
        if step is None:  # a copy unpickled where the library cannot be loaded: the Python tick, same moves
            moved = [(int(i), int(c), int(v)) for i, c, v in super().step()]
            self.waited = [int(c) for c in self.waited]
            return moved
        self._tick += 1
        st = self._struct
        if st is None:  # new, or a copy (pickling drops it: the addresses are the original's)
            st = self._struct = self._c_struct()
        st.tick = self._tick
        nm = step(*self._args)
        self.moves += nm
        flat = self._moved[: 3 * nm].tolist()
        nw = int(self._n_waited[0])
        self.waited = self._waited_buf[:nw].tolist() if nw else []
        return list(zip(flat[0::3], flat[1::3], flat[2::3], strict=True))


if __name__ == "__main__":  # scripts/setup.sh: build the library now, not in the first run
    import sys

    built = build_library()
    print(f"compiled PIBT core: {built}" if built else "compiled PIBT core: not built (no C compiler)")
    sys.exit(0 if built else 1)
