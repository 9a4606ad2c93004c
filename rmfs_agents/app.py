"""The interactive RMFS app: a Mesa ``SolaraViz`` page (``rmfs viz``, or ``solara run examples/app.py``).

What it shows, per browser session:

* the warehouse grid (aisles, shelves, picking stations, chargers) with the robots coloured by what they do
  and ringed by battery level (:class:`rmfs_agents.viz.GridRenderer`);
* live KPI plots: completed tasks, revenue, utilisation, robots bound for stations
  (:class:`rmfs_agents.viz.KpiPlotter`);
* the last allocation decision: the offered (robot, task) pairs with the policy's scores (Q advantages,
  bids, negated travel times) and any per-pair ``decision.info`` arrays, what was assigned, accepted but
  dropped by Eq. 2-4, or refused (:func:`rmfs_agents.viz.decision_html`);
* the latest bus messages (:func:`rmfs_agents.viz.bus_html`).

Controls (sidebar): Mesa's Reset / Play / Step, play and render intervals, and the model parameters:
policy (from ``policies.base.registered_policies()``), robots, tasks and an integer seed slider. A new
parameter takes effect on **Reset**.

Each session gets its own model: :func:`Page` builds it with ``solara.use_memo`` inside the session's
render, and ``SolaraViz`` keeps it in per-session reactive state. (A model built at module level would be
shared by every browser tab, because Solara executes the app file once per server.)

This module lives inside the package so that ``rmfs viz`` finds it in an installed copy;
``examples/app.py`` re-exports its :func:`Page`.
"""

from __future__ import annotations

import threading
from typing import Any

import solara
from mesa.visualization import SolaraViz
from mesa.visualization import solara_viz as _solara_viz
from mesa.visualization.utils import update_counter

from policies.base import registered_policies
from rmfs_agents.model import RMFSModel
from rmfs_agents.viz import GridRenderer, KpiPlotter, bus_html, decision_html

#: Initial parameter values (the paper's scenario).
DEFAULTS: dict[str, Any] = {"policy": "greedy", "n_robots": 10, "n_tasks": 180, "seed": 0}

#: Milliseconds between steps while playing (Mesa's default is 100). It must stay above the time a render
#: pass takes: Mesa's play thread changes state after every step, and a click that re-renders while that
#: happens during every pass ends in reacton's "Too many renders triggered".
PLAY_INTERVAL_MS = 50


class VizModel(RMFSModel):
    """:class:`RMFSModel` with the app's parameters as explicit keywords.

    Mesa's ``SolaraViz`` checks the ``model_params`` names against the model's ``__init__`` signature and
    re-creates the model on Reset with ``VizModel(**params)``.

    Args:
        policy: A registered policy name.
        n_robots: Fleet size.
        n_tasks: Tasks of the allocation cycle.
        seed: The one seed of all randomness.
        **kwargs: More flat overrides for :class:`RMFSModel` (e.g. ``threshold_pct=20``).
    """

    def __init__(
        self,
        policy: str = DEFAULTS["policy"],
        n_robots: int = DEFAULTS["n_robots"],
        n_tasks: int = DEFAULTS["n_tasks"],
        seed: int = DEFAULTS["seed"],
        **kwargs: Any,
    ) -> None:
        super().__init__(policy=policy, seed=int(seed), n_robots=int(n_robots), n_tasks=int(n_tasks), **kwargs)


def model_params() -> dict[str, dict[str, Any]]:
    """Return the user-adjustable parameters in Mesa's ``model_params`` format.

    The seed is a ``SliderInt`` (an integer; Mesa 3.3's ``InputText`` would hand the model a string).
    """
    policies = registered_policies()
    return {
        "policy": {"type": "Select", "value": DEFAULTS["policy"], "values": policies, "label": "Policy"},
        "n_robots": {"type": "SliderInt", "value": DEFAULTS["n_robots"], "min": 1, "max": 200, "step": 1,
                     "label": "Robots"},
        "n_tasks": {"type": "SliderInt", "value": DEFAULTS["n_tasks"], "min": 10, "max": 1000, "step": 10,
                    "label": "Tasks"},
        "seed": {"type": "SliderInt", "value": DEFAULTS["seed"], "min": 0, "max": 999, "step": 1,
                 "label": "Seed"},
    }


class _Locked:
    """A renderer whose frames are drawn under a lock.

    Mesa's Play loop re-renders the components from its own thread while a button click re-renders them
    from the UI thread; one matplotlib figure must not be drawn by both at once.
    """

    def __init__(self, renderer: GridRenderer | KpiPlotter) -> None:
        self.renderer = renderer
        self.lock = threading.Lock()

    def png(self, model: RMFSModel) -> bytes:
        with self.lock:
            return self.renderer.update(model).to_png()


def _image_card(model: RMFSModel, title: str, make, css: str) -> solara.Element:
    """A card showing a PNG drawn by a per-session drawer, redrawn on every Mesa step."""
    update_counter.get()  # re-render on every Mesa step (Mesa wraps only plain functions)
    drawer = solara.use_memo(lambda: _Locked(make(model)), [model])
    png = solara.use_memo(lambda: drawer.png(model), [drawer, model.steps])
    with solara.Card(title, margin=0) as card:
        solara.Image(png, format="png", classes=[css])
    return card


@solara.component
def GridView(model: RMFSModel) -> solara.Element:
    """The warehouse grid with the robots (one reused matplotlib figure per session and model)."""
    return _image_card(model, "Warehouse", GridRenderer, "rmfs-grid")


@solara.component
def KpiView(model: RMFSModel) -> solara.Element:
    """Live KPI plots (redrawn when the datacollector has a new row)."""
    return _image_card(model, "KPIs", lambda _m: KpiPlotter(), "rmfs-kpi")


@solara.component
def DecisionView(model: RMFSModel) -> solara.Element:
    """The last allocation decision: offered pairs, scores, assigned / dropped / refused."""
    update_counter.get()  # re-render on every Mesa step (Mesa wraps only plain functions)
    record = model.decisions[-1] if model.decisions else None
    text = solara.use_memo(lambda: decision_html(record), [record])
    with solara.Card("Last allocation decision", margin=0) as card:
        solara.HTML(tag="div", unsafe_innerHTML=text, classes=["rmfs-decision"],
                    style="max-height:520px;overflow:auto")
    return card


@solara.component
def BusView(model: RMFSModel) -> solara.Element:
    """The latest messages on the bus."""
    update_counter.get()  # re-render on every Mesa step (Mesa wraps only plain functions)
    with solara.Card("Bus messages", margin=0) as card:
        text = solara.use_memo(lambda: bus_html(model), [model, model.steps])
        solara.HTML(tag="div", unsafe_innerHTML=text, classes=["rmfs-bus"],
                    style="max-height:520px;overflow:auto")
    return card


COMPONENTS = [(GridView, 0), (KpiView, 0), (DecisionView, 0), (BusView, 0)]

#: Where the panels sit in SolaraViz's draggable grid (12 columns, rows of about 40 px): the warehouse
#: on the left, KPIs and the decision on the right, the bus underneath.
PANEL_LAYOUT: list[dict[str, Any]] = [
    {"i": 0, "x": 0, "y": 0, "w": 6, "h": 20, "moved": False},
    {"i": 1, "x": 6, "y": 0, "w": 6, "h": 10, "moved": False},
    {"i": 2, "x": 6, "y": 10, "w": 6, "h": 13, "moved": False},
    {"i": 3, "x": 0, "y": 23, "w": 12, "h": 9, "moved": False},
]

_mesa_initial_layout = getattr(_solara_viz, "make_initial_grid_layout", None)


def _initial_layout(num_components: int) -> list[dict[str, Any]]:
    """Mesa 3.3 gives every panel the same half-width, 10-row cell; ours need different sizes."""
    if num_components == len(PANEL_LAYOUT) or _mesa_initial_layout is None:
        return [dict(item) for item in PANEL_LAYOUT[:num_components]]
    return _mesa_initial_layout(num_components)


if _mesa_initial_layout is not None:  # Mesa 3.3 has no argument for the initial layout, so set its default
    _solara_viz.make_initial_grid_layout = _initial_layout


@solara.component
def Page() -> solara.Element:
    """The app: a fresh model for this browser session inside Mesa's ``SolaraViz``."""
    model = solara.use_memo(lambda: VizModel(**DEFAULTS), [])
    return SolaraViz(
        model,
        components=COMPONENTS,
        model_params=model_params(),
        name="RMFS: multi-robot task allocation",
        play_interval=PLAY_INTERVAL_MS,
    )
