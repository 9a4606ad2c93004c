"""Process set-up for long runs: the garbage collector frozen once start-up is over.

A paper cycle allocates about 10,000 container objects that live as long as the model (grid cells,
shelves, messages, tasks). CPython counts them towards its next full collection, which walks *every*
tracked object of the process: the 120,000 of numpy, Mesa and pydantic, and with torch several times
that. In a process that runs cycle after cycle, one full collection came every four or five cycles, about
80 ms each: 10-15 % of the paper cycle's time (``docs/benchmarks.md``, "Garbage collection").

``gc.freeze()`` moves every object alive at that moment to a permanent generation that collections skip.
It is the process owner's call, not a library's: an object frozen is never collected, even if it becomes
garbage in a reference cycle later. So the library does nothing by itself. The ``rmfs`` command line, its
worker processes and the training actors ask for it (:func:`freeze_after_startup`), and a script may do
the same. The freeze then happens once, just before the process's first model is made: the objects frozen
are the modules imported by then and what the caller holds; the model itself, and every later one, is
collected as usual. Modules imported later (torch, by the first learner of ``rmfs run``) are not frozen;
``rmfs train`` builds its learner first, so there torch is.
"""

from __future__ import annotations

import gc

__all__ = ["freeze_after_startup", "startup_done"]

_state = {"asked": False, "frozen": False}


def freeze_after_startup(enabled: bool = True) -> None:
    """Ask for ``gc.freeze()`` once start-up is over (just before this process makes its first model).

    Args:
        enabled: ``False`` takes the request back (objects already frozen stay frozen).
    """
    _state["asked"] = bool(enabled)


def startup_done() -> bool:
    """Called before each :class:`~rmfs_agents.model.RMFSModel` is made; freezes if asked, the first time.

    Returns:
        Whether this call froze the objects alive now.
    """
    if not _state["asked"] or _state["frozen"]:
        return False
    _state["frozen"] = True
    gc.freeze()  # no collection first: a full one costs more than a paper cycle gains from it
    return True
