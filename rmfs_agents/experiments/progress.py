"""Progress of long commands on stderr: a bar on a terminal, throttled lines in a log.

One way for every long command (``rmfs run --progress``, ``rmfs train``, ``rmfs compare``, ``rmfs
train-sweep``, ``rmfs protocol``, ``examples/sb3_maskable_ppo.py``) to say how far it is and when it will
be done. A :class:`Progress` counts *steps* (tasks, episodes, runs, timesteps) towards a total:

* on a terminal (the stream's ``isatty()``) it draws a ``tqdm`` bar with the rate and the ETA;
* elsewhere (a log file, a pipe, CI) it writes one line per step of progress, e.g.
  ``rmfs protocol: 3/12 runs (25 %), elapsed 1m02s, ETA 3m06s, variant=dqn``, but at most one line per
  ``min_interval_s`` seconds (5 s) and per ``min_fraction`` of the work (1 %), so a log of a long run
  stays readable; the last step always gets its line, and a silent stretch never lasts longer than
  ``heartbeat_s`` (5 minutes) once a step has finished;
* with ``enabled=False`` (the commands' ``--no-progress``) it writes nothing at all.

The ETA is the remaining steps at the rate of the steps done since the start (steps counted with
``timed=False``, e.g. the episodes a resumed run already has, do not count towards the rate).

Example::

    with Progress(total=len(jobs), desc="rmfs compare", unit="runs") as bar:
        for job in jobs:
            run(job)
            bar.update(1, policy=job["policy"])
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any

__all__ = ["Progress", "format_seconds"]


def format_seconds(seconds: float | None) -> str:
    """A duration for people: ``"42s"``, ``"3m06s"``, ``"2h05m"``; ``"?"`` when unknown."""
    if seconds is None or seconds != seconds or seconds < 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


class Progress:
    """Progress towards ``total`` steps, shown on ``stream`` (stderr by default).

    Args:
        total: Steps of the whole work (``None``: unknown, no percentage or ETA).
        desc: What is done, the start of every line (e.g. ``"rmfs train improved_dqn"``).
        unit: What the steps are, in the plural (``"episodes"``, ``"runs"``, ``"tasks"``).
        enabled: ``False``: show nothing (``--no-progress``).
        stream: Where to write (default ``sys.stderr``); a bar if it is a terminal, else lines.
        initial: Steps already done before this start (a resumed run); not counted towards the rate.
        min_interval_s: Lines (not on a terminal) at most this often (seconds).
        min_fraction: ... and only after at least this share of ``total`` since the last line.
        heartbeat_s: ... unless this many seconds passed since the last line (then one line anyway).
        force_bar: Draw the bar even when ``stream`` is not a terminal (tests, ``tqdm`` look in logs).
    """

    def __init__(
        self,
        total: int | float | None,
        desc: str,
        unit: str = "steps",
        *,
        enabled: bool = True,
        stream: IO[str] | None = None,
        initial: int | float = 0,
        min_interval_s: float = 5.0,
        min_fraction: float = 0.01,
        heartbeat_s: float = 300.0,
        force_bar: bool = False,
    ) -> None:
        self.total = total
        self.desc = desc
        self.unit = unit
        self.enabled = bool(enabled)
        self.stream = stream if stream is not None else sys.stderr
        self.n = initial
        self.min_interval_s = float(min_interval_s)
        self.min_fraction = float(min_fraction)
        self.heartbeat_s = float(heartbeat_s)
        self.postfix: dict[str, Any] = {}
        self._untimed = initial  # steps that say nothing of the rate
        self._t0 = time.monotonic()
        self._last_t: float | None = None
        self._last_n = initial
        self._closed = False
        self._bar = None
        self.lines = 0  # lines written (not on a terminal)
        if self.enabled and (force_bar or _isatty(self.stream)):
            from tqdm import tqdm

            self._bar = tqdm(
                total=total, initial=initial, desc=desc, unit=unit, file=self.stream, dynamic_ncols=True
            )

    # ------------------------------------------------------------------------------ counting
    def update(self, n: int | float = 1, *, timed: bool = True, **postfix: Any) -> None:
        """``n`` more steps are done; ``postfix`` items are shown after the counts (``loss=0.12``).

        Args:
            n: Steps just done.
            timed: ``False`` for steps that took no time here (e.g. kept from before): the rate and the
                ETA leave them out.
            **postfix: Values shown beside the counts, replacing those of earlier calls of the same name.
        """
        if not timed:
            self._untimed += n
        self.set(self.n + n, **postfix)

    def set(self, n: int | float, *, total: int | float | None = None, **postfix: Any) -> None:
        """Set the steps done to ``n`` (and the total, if it changed); shows the progress if it is time."""
        if self._closed:
            return
        self.n = n
        if total is not None:
            self.total = total
        self.postfix.update(postfix)
        if not self.enabled:
            return
        if self._bar is not None:
            if total is not None:
                self._bar.total = total
            self._bar.n = n
            if self.postfix:
                self._bar.set_postfix({k: _fmt(v) for k, v in self.postfix.items()}, refresh=False)
            self._bar.refresh()
            return
        if self._due():
            self._line()

    def close(self) -> None:
        """End the progress: the bar is closed; in a log, a last line if the last step had none."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
        elif self.n != self._last_n:
            self._line()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------ the lines
    def eta_s(self) -> float | None:
        """Seconds still to go at the rate so far (``None``: unknown)."""
        timed = self.n - self._untimed
        if not self.total or timed <= 0:
            return None
        elapsed = time.monotonic() - self._t0
        return max(0.0, (self.total - self.n) * elapsed / timed)

    def text(self) -> str:
        """The progress as one line, e.g. ``"rmfs compare: 3/12 runs (25 %), elapsed 4s, ETA 12s"``."""
        elapsed = format_seconds(time.monotonic() - self._t0)
        count = f"{_fmt(self.n)}/{_fmt(self.total)}" if self.total else _fmt(self.n)
        parts = [f"{count} {self.unit}"]
        if self.total:
            parts[0] += f" ({100 * self.n / self.total:.0f} %)"
        parts.append(f"elapsed {elapsed}")
        if self.total:
            parts.append("done" if self.n >= self.total else f"ETA {format_seconds(self.eta_s())}")
        parts += [f"{k}={_fmt(v)}" for k, v in self.postfix.items()]
        return f"{self.desc}: {', '.join(parts)}"

    def _due(self) -> bool:
        if self.total and self.n >= self.total:
            return self.n != self._last_n  # the end, once
        now = time.monotonic()
        since = now - (self._last_t if self._last_t is not None else self._t0)
        if since >= self.heartbeat_s and self.n != self._last_n:
            return True
        if since < self.min_interval_s:
            return False
        return not self.total or (self.n - self._last_n) >= self.min_fraction * self.total

    def _line(self) -> None:
        print(self.text(), file=self.stream, flush=True)
        self.lines += 1
        self._last_t = time.monotonic()
        self._last_n = self.n


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or odd stream
        return False


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if v != int(v) or abs(v) >= 1e6 else f"{int(v)}"
    return str(v)
