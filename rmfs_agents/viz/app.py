"""The interactive RMFS app: a Mesa ``SolaraViz`` page (``rmfs viz``, or ``solara run examples/app.py``).

What it shows, per browser session:

* the warehouse grid (aisles, shelves, picking stations, chargers) with the robots coloured by what they do
  and ringed by battery level (:class:`rmfs_agents.viz.render.GridRenderer`);
* live KPI plots: completed tasks, revenue, utilisation, robots bound for stations
  (:class:`rmfs_agents.viz.kpi_plots.KpiPlotter`);
* the last allocation decision: the offered (robot, task) pairs with the policy's scores (Q advantages,
  bids, negated travel times) and any per-pair ``decision.info`` arrays, what was assigned, accepted but
  dropped by Eq. 2-4, or refused (:func:`rmfs_agents.viz.html_panels.decision_html`);
* the latest bus messages (:func:`rmfs_agents.viz.html_panels.bus_html`).

Robots are ``R0`` ... ``R{N-1}`` in every panel, as in ``model.explain()`` and the decision context (their
registry row ``robot.idx``, not their Mesa ``unique_id``; see :mod:`rmfs_agents.measures.explain`).

Controls (sidebar): Mesa's Reset / Play / Step, play and render intervals, and the model parameters:
policy (from ``policies.base.registered_policies()``), robots, tasks and an integer seed slider. Every
slider shows its value (:data:`SLIDER_VALUES_CSS`). A new parameter takes effect on **Reset**; the line
above the panels names the parameters of the model on screen.

Each session gets its own model: :func:`Page` builds it with ``solara.use_memo`` inside the session's
render and keeps it in a per-session reactive variable, which it hands to ``SolaraViz``: Mesa's Reset
puts the new model there, and the panels follow. (A model built at module level would be shared by every
browser tab, because Solara executes the app file once per server.) ``SolaraViz`` gets no components, so it
draws the sidebar and no "Page 0" tab; :func:`Panels` lays the panels out in Solara's ``GridDraggable``.
Only public API is used: ``SolaraViz`` and its ``model_params``, Solara components and CSS.

This module lives inside the package so that ``rmfs viz`` finds it in an installed copy;
``examples/app.py`` re-exports its :func:`Page`.
"""

from __future__ import annotations

import importlib.util
import threading
from typing import Any

import solara
from mesa.visualization import SolaraViz
from mesa.visualization.utils import update_counter

from policies.base import NO_TORCH_POLICY, registered_policies
from rmfs_agents.model import RMFSModel
from rmfs_agents.viz.html_panels import bus_html, decision_html
from rmfs_agents.viz.kpi_plots import KpiPlotter
from rmfs_agents.viz.render import GridRenderer

#: Initial parameter values (the paper's scenario); the improved DQN where torch is installed.
DEFAULTS: dict[str, Any] = {
    "policy": "improved_dqn" if importlib.util.find_spec("torch") else NO_TORCH_POLICY,
    "n_robots": 10,
    "n_tasks": 180,
    "seed": 0,
}

#: Milliseconds between steps while playing (Mesa's default is 100). It must stay above the time a render
#: pass takes: Mesa's play thread changes state after every step, and a click that re-renders while that
#: happens during every pass ends in reacton's "Too many renders triggered". A pass took 36-53 ms on a quiet
#: machine and 74-150 ms on a loaded one (docs/benchmarks.md); 50 ms failed there once, so 150 ms.
PLAY_INTERVAL_MS = 150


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
        super().__init__(
            policy=policy, seed=int(seed), n_robots=int(n_robots), n_tasks=int(n_tasks), **kwargs
        )


def model_params() -> dict[str, dict[str, Any]]:
    """Return the user-adjustable parameters in Mesa's ``model_params`` format.

    The seed is a ``SliderInt`` (an integer; Mesa 3.3's ``InputText`` would hand the model a string).
    """
    policies = registered_policies()
    return {
        "policy": {"type": "Select", "value": DEFAULTS["policy"], "values": policies, "label": "Policy"},
        "n_robots": {
            "type": "SliderInt",
            "value": DEFAULTS["n_robots"],
            "min": 1,
            "max": 200,
            "step": 1,
            "label": "Robots",
        },
        "n_tasks": {
            "type": "SliderInt",
            "value": DEFAULTS["n_tasks"],
            "min": 10,
            "max": 1000,
            "step": 10,
            "label": "Tasks",
        },
        "seed": {
            "type": "SliderInt",
            "value": DEFAULTS["seed"],
            "min": 0,
            "max": 999,
            "step": 1,
            "label": "Seed",
        },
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
        solara.HTML(
            tag="div",
            unsafe_innerHTML=text,
            classes=["rmfs-decision"],
            style="max-height:520px;overflow:auto",
        )
    return card


@solara.component
def BusView(model: RMFSModel) -> solara.Element:
    """The latest messages on the bus."""
    update_counter.get()  # re-render on every Mesa step (Mesa wraps only plain functions)
    with solara.Card("Bus messages", margin=0) as card:
        text = solara.use_memo(lambda: bus_html(model), [model, model.steps])
        solara.HTML(
            tag="div", unsafe_innerHTML=text, classes=["rmfs-bus"], style="max-height:520px;overflow:auto"
        )
    return card


@solara.component
def ScenarioLine(model: RMFSModel) -> solara.Element:
    """One line naming the parameters of the model on screen (the sidebar's new values apply on Reset)."""
    cfg = model.config
    text = (
        f"This model: policy {getattr(model.policy, 'name', cfg.policy)}, {len(model.robots)} robots "
        f"(R0 ... R{len(model.robots) - 1}), {cfg.orders.n_tasks} tasks, seed {cfg.seed}. "
        "Changed parameters take effect on Reset."
    )
    return solara.Text(text, classes=["rmfs-scenario"], style="font-size:13px;padding:2px 8px")


#: The panels, in :data:`PANEL_LAYOUT` order, as Mesa's ``(component, page)`` pairs: :func:`Panels` lays them
#: out itself, and ``SolaraViz(model, components=COMPONENTS)`` shows them on Mesa's own page (with its tab).
COMPONENTS = [(GridView, 0), (KpiView, 0), (DecisionView, 0), (BusView, 0)]

#: Where the panels sit in the draggable grid (12 columns, rows of about 40 px): the warehouse on the left,
#: KPIs and the decision on the right, the bus underneath.
PANEL_LAYOUT: list[dict[str, Any]] = [
    {"i": 0, "x": 0, "y": 0, "w": 6, "h": 20, "moved": False},
    {"i": 1, "x": 6, "y": 0, "w": 6, "h": 10, "moved": False},
    {"i": 2, "x": 6, "y": 10, "w": 6, "h": 13, "moved": False},
    {"i": 3, "x": 0, "y": 23, "w": 12, "h": 9, "moved": False},
]

#: Page CSS: Vuetify shows a slider's value in a bubble over its thumb only while it is dragged (Mesa's
#: ``UserInputs`` makes its sliders with Solara's default ``thumb_label=True``). These rules keep the bubble
#: shown, and make room above each slider for it, so that every slider shows its value.
SLIDER_VALUES_CSS = """
.v-slider__thumb-label-container { display: block !important; }
.v-input__slider { padding-top: 26px; }
"""


@solara.component
def Panels(model: RMFSModel) -> solara.Element:
    """The four panels in a draggable, resizable grid (Solara's ``GridDraggable``)."""
    layout, set_layout = solara.use_state([dict(item) for item in PANEL_LAYOUT])
    with solara.Column(gap="0px") as main:
        ScenarioLine(model)
        solara.GridDraggable(
            items=[component(model) for component, _page in COMPONENTS],
            grid_layout=layout,
            resizable=True,
            draggable=True,
            on_grid_layout=set_layout,
        )
    return main


@solara.component
def Page() -> solara.Element:
    """The app: a fresh model for this browser session, Mesa's ``SolaraViz`` sidebar, and the panels.

    The model lives in a per-session reactive variable that ``SolaraViz`` shares: its Reset puts the new
    model there and the panels follow. ``SolaraViz`` gets no components, so it draws the sidebar (controls,
    model parameters, step counter) and no page tabs; the panels are laid out here.
    """
    initial = solara.use_memo(lambda: VizModel(**DEFAULTS), [])
    model = solara.use_reactive(initial)
    solara.Style(SLIDER_VALUES_CSS)
    SolaraViz(
        model,
        components=[],
        model_params=model_params(),
        name="RMFS: multi-robot task allocation",
        play_interval=PLAY_INTERVAL_MS,
    )
    Panels(model.value)
