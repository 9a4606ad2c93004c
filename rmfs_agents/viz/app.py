"""The interactive RMFS app: a Mesa ``SolaraViz`` page (``rmfs viz``, or ``solara run examples/app.py``).

What it shows, per browser session (``docs/teaching.md``, "Reading the app"):

* the warehouse (:func:`GridView`): the grid drawn by :class:`rmfs_agents.viz.render.GridRenderer` with the
  names of robots, stations and chargers and the station queue counts on it, a hover area over every
  robot, station and charger (:func:`rmfs_agents.viz.map_panels.grid_html`), the full legend and the
  station queues (:mod:`rmfs_agents.viz.labels`); it fits a 1280 x 720 window;
* live KPI plots: completed tasks, revenue, utilisation, robots bound for stations
  (:class:`rmfs_agents.viz.kpi_plots.KpiPlotter`);
* one robot picked from a list: state, battery, task and plan (:func:`RobotView`);
* the last allocation decision: the offered (robot, task) pairs with only the columns the policy uses and
  a plain-words reason per row (:func:`rmfs_agents.viz.html_panels.decision_html`,
  :mod:`rmfs_agents.viz.decision_text`);
* the latest bus messages (:func:`rmfs_agents.viz.html_panels.bus_html`).

Robots are ``R0`` ... ``R{N-1}`` in every panel, as in ``model.explain()`` and the decision context (their
registry row ``robot.idx``, not their Mesa ``unique_id``; see :mod:`rmfs_agents.measures.explain`).

Controls (sidebar): Mesa's Reset / Play / Step, play interval and render interval (model steps per frame,
:data:`STEPS_PER_FRAME` by default, so that Play shows 25-40 steps/s), and the model parameters:
policy (from ``policies.base.registered_policies()``), robots, tasks and an integer seed slider. Every
slider shows its value (:data:`SLIDER_VALUES_CSS`). A new parameter takes effect on **Reset**; the line
above the panels names the parameters of the model on screen.

Each session gets its own model: :func:`Page` builds it with ``solara.use_memo`` inside the session's
render and keeps it in a per-session reactive variable, which it hands to ``SolaraViz``: Mesa's Reset
puts the new model there, and the panels follow. (A model built at module level would be shared by every
browser tab, because Solara executes the app file once per server.) ``SolaraViz`` gets no components, so it
draws the sidebar and no "Page 0" tab; :func:`Panels` lays the panels out in two columns.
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
from rmfs_agents.measures.explain import robot_label
from rmfs_agents.model import RMFSModel
from rmfs_agents.viz.html_panels import bus_html, decision_html
from rmfs_agents.viz.kpi_plots import KpiPlotter
from rmfs_agents.viz.launcher import skip_solara_call_home
from rmfs_agents.viz.map_panels import grid_html, legend_html, robot_html, stations_html
from rmfs_agents.viz.raster import png_bytes
from rmfs_agents.viz.render import GridRenderer

skip_solara_call_home()

#: Initial parameter values (the paper's scenario); the improved DQN where torch is installed.
DEFAULTS: dict[str, Any] = {
    "policy": "improved_dqn" if importlib.util.find_spec("torch") else NO_TORCH_POLICY,
    "n_robots": 10,
    "n_tasks": 180,
    "seed": 0,
}

#: Milliseconds between frames while playing (Mesa's default is 100). It must stay above the time a render
#: pass takes: Mesa's play thread changes state after every frame, and a click that re-renders while that
#: happens during every pass ends in reacton's "Too many renders triggered". A pass took 36-53 ms on a quiet
#: machine and 74-150 ms on a loaded one (docs/benchmarks.md); 50 ms failed there once, so 150 ms.
PLAY_INTERVAL_MS = 150

#: Model steps per frame (Mesa's "Render Interval (steps)" slider, which Step and Play both advance by; the
#: slider takes odd values 1, 3, 5, ...): a step of the paper's scenario costs about 1 ms, a frame (every
#: panel, server and browser) 150-300 ms on two busy cores, so drawing every step plays about 3 steps/s;
#: drawing every 15th plays 30-40 steps/s (``benchmarks/bench_app.py``). Set the slider to 1 to follow one
#: decision at a time.
STEPS_PER_FRAME = 15

#: The KPI plots are drawn again every this many model steps (and when the cycle ends): a new KPI row comes
#: every ``collect_every`` = 10 steps, and drawing the four plots costs 40-130 ms, the most of a frame.
KPI_EVERY_STEPS = 30

#: Width of the warehouse picture in pixels (its height follows the grid: 28 x 38 cells -> 400 x 591); the
#: page scales it down to fit the window's height (``max-height: calc(100vh - 165px)``).
GRID_WIDTH_PX = 400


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

    def grid(self, model: RMFSModel) -> str:
        """The warehouse picture with its hover areas (:func:`rmfs_agents.viz.map_panels.grid_html`)."""
        with self.lock:
            renderer = self.renderer
            pixels = renderer.update(model).to_array()
            return grid_html(renderer, model, png_bytes(pixels), pixels.shape[:2])


def make_grid_renderer(model: RMFSModel) -> GridRenderer:
    """The app's warehouse renderer: names on robots, stations and chargers, queue counts, no legend."""
    return GridRenderer(model, width_px=GRID_WIDTH_PX, legend=False, labels=True)


@solara.component
def GridView(model: RMFSModel) -> solara.Element:
    """The warehouse: the picture (hover a robot, station or charger), its legend and the station queues."""
    update_counter.get()  # re-render on every Mesa step (Mesa wraps only plain functions)
    drawer = solara.use_memo(lambda: _Locked(make_grid_renderer(model)), [model])
    text = solara.use_memo(lambda: drawer.grid(model), [drawer, model.steps])
    stations = solara.use_memo(lambda: stations_html(model), [model, model.steps])
    row_style = "align-items:flex-start;flex-wrap:nowrap;padding:4px"
    with solara.Card(margin=0, classes=["rmfs-warehouse"]) as card, solara.Row(gap="8px", style=row_style):
        solara.HTML(tag="div", unsafe_innerHTML=text, classes=["rmfs-grid-view"])
        with solara.Column(gap="4px", style="min-width:170px;max-width:220px"):
            solara.HTML(tag="div", unsafe_innerHTML=_TITLE, classes=["rmfs-warehouse-title"])
            solara.HTML(tag="div", unsafe_innerHTML=_LEGEND, classes=["rmfs-legend-box"])
            solara.HTML(tag="div", unsafe_innerHTML=stations, classes=["rmfs-station-box"])
    return card


_LEGEND = legend_html()
_TITLE = (
    '<div style="font-size:14px;font-weight:500">Warehouse</div>'
    '<div style="font-size:11px">Hover a robot, station or charger for its state; pick a robot in the '
    "Robot panel for its task and plan.</div>"
)


@solara.component
def RobotView(model: RMFSModel) -> solara.Element:
    """Pick a robot (R0 ...) and read its state, battery, task and plan."""
    update_counter.get()  # re-render on every Mesa step (Mesa wraps only plain functions)
    names = [robot_label(r.idx) for r in model.robots]
    chosen = solara.use_reactive(names[0] if names else "")
    name = chosen.value if chosen.value in names else (names[0] if names else "")
    with solara.Card("Robot", margin=0) as card:
        if names:
            solara.Select(
                "Robot",
                values=names,
                value=name,
                on_value=chosen.set,
                dense=True,
                classes=["rmfs-robot-select"],
            )
            text = robot_html(model, names.index(name))
            solara.HTML(tag="div", unsafe_innerHTML=text, classes=["rmfs-robot"])
    return card


@solara.component
def KpiView(model: RMFSModel) -> solara.Element:
    """Live KPI plots (redrawn every :data:`KPI_EVERY_STEPS` steps, when the datacollector has new rows)."""
    update_counter.get()  # re-render on every Mesa step (Mesa wraps only plain functions)
    drawer = solara.use_memo(lambda: _Locked(KpiPlotter(width_px=400, height_px=260)), [model])
    every = KPI_EVERY_STEPS
    png = solara.use_memo(lambda: drawer.png(model), [drawer, model.steps // every, model.running])
    with solara.Card("KPIs", margin=0) as card:
        solara.Image(png, format="png", classes=["rmfs-kpi"])
    return card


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
    return solara.Text(text, classes=["rmfs-scenario"], style="font-size:12px;padding:0 4px 2px 4px")


#: The panels as Mesa's ``(component, page)`` pairs (``SolaraViz(model, components=COMPONENTS)`` shows them on
#: Mesa's own page); :func:`Panels` lays them out itself.
COMPONENTS = [(GridView, 0), (KpiView, 0), (RobotView, 0), (DecisionView, 0), (BusView, 0)]


#: Page CSS: Vuetify shows a slider's value in a bubble over its thumb only while it is dragged (Mesa's
#: ``UserInputs`` makes its sliders with Solara's default ``thumb_label=True``). These rules keep the bubble
#: shown, and make room above each slider for it, so that every slider shows its value.
SLIDER_VALUES_CSS = """
.v-slider__thumb-label-container { display: block !important; }
.v-input__slider { padding-top: 26px; }
"""


@solara.component
def Panels(model: RMFSModel) -> solara.Element:
    """The panels: the warehouse left (it fits a 1280 x 720 window); KPIs, robot, decision, bus right."""
    with solara.Column(gap="0px") as main:
        ScenarioLine(model)
        with solara.Row(gap="8px", style="align-items:flex-start;flex-wrap:wrap"):
            with solara.Column(gap="8px", style="flex:0 0 auto"):
                GridView(model)
            with solara.Column(gap="8px", style="flex:1 1 380px;min-width:340px"):
                KpiView(model)
                RobotView(model)
                DecisionView(model)
                BusView(model)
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
        render_interval=STEPS_PER_FRAME,
    )
    Panels(model.value)
