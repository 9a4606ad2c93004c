"""The policy protocol and the name registry.

Every allocation policy - heuristics, auctions, learning agents - is a plain object with a
``decide(context) -> Decision`` method (see :mod:`rmfs_agents.decision`), plus optional hooks that a
learning policy or a planning policy needs. Policies are registered by name so that a config file,
the CLI and ``mesa.batch_run`` can choose one with a string::

    @register_policy("my_policy")
    class MyPolicy(BasePolicy):
        def decide(self, ctx):
            ...

The same policy object serves simulation, training and evaluation.

Three kinds of names choose a policy (``docs/plugins.md``):

* a built-in name (``greedy``, ``queue_aware``, ``improved_dqn``, ...): the modules of this package that
  register them are imported on first use;
* the name of an entry point of the group ``rmfs_agents.policies`` of an installed package (value
  ``module:Class``), found with :func:`importlib.metadata.entry_points`; a built-in name always wins;
* ``package.module:ClassName``: that module is imported and the class is used as it is, not registered.

The learning policies (``dqn``, ``improved_dqn``) need torch, an extra (``pip install -e '.[learn]'``).
Without it they stay listed, and choosing one raises :class:`PolicyUnavailable` with the install command.

A plugin's own failures are not the user's bad input: an exception (``SystemExit`` and, while importing or
constructing, ``KeyboardInterrupt`` included) raised while importing a plugin, constructing it, or in its
``reset``, ``decide``, ``observe`` or ``end_episode`` becomes a :class:`PolicyError` naming the policy and
the call, with the plugin's exception as its ``__cause__`` (``rmfs`` prints one line, then the plugin's
traceback, and exits with status 4). A plugin is any policy whose class lives outside this package.
"""

from __future__ import annotations

import contextlib
import difflib
import re
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from rmfs_agents.decision import Decision, DecisionContext, DecisionRecord
    from rmfs_agents.fleet import ScenarioView


@runtime_checkable
class Policy(Protocol):
    """What the scheduling layer calls. Only ``name`` and ``decide`` are required."""

    name: str

    def decide(self, ctx: DecisionContext) -> Decision:
        """Return the (robot, task) pairs this policy accepts in this epoch."""
        ...


class BasePolicy:
    """Convenience base class with no-op hooks. Subclasses implement :meth:`decide`.

    Hooks, called by the model:
        * :meth:`reset` when a model (episode) starts using the policy, with the scenario's
          :class:`~rmfs_agents.fleet.ScenarioView` (a policy never sees the model itself);
        * :meth:`observe` after every decision epoch, with the record (context, answer, executed
          assignment, Eq. 7 rewards) - a learning policy builds its transitions here;
        * :meth:`end_episode` when the allocation cycle is complete.

    A planning policy (``plans_ahead = True``, the rollout planner of :mod:`policies.rollout`) is the one
    exception to "never sees the model": before each :meth:`decide` the picking agent sets its
    ``look_ahead`` to a callable ``look_ahead(policy) -> Snapshot`` whose copies of the model are paused
    at this epoch and run by ``policy`` (:mod:`rmfs_agents.snapshot`).
    """

    name: str = "base"
    #: Whether the policy learns from :meth:`observe` (training mode).
    learning: bool = False
    #: Whether the policy simulates copies of the model before deciding (see the class docstring).
    plans_ahead: bool = False
    #: Whether the policy decides charging (``energy.charge_options_pct``): it is then also asked, with a
    #: context of no tasks, when free robots that may charge have no task to take (a charge-only epoch).
    decides_charging: bool = False

    def reset(self, scenario: ScenarioView) -> None:
        """Called once when a model starts using this policy (layout, timing, the seeded generator)."""

    def decide(self, ctx: DecisionContext) -> Decision:  # pragma: no cover - abstract
        """Return the (robot, task) pairs this policy accepts in this epoch."""
        raise NotImplementedError

    def observe(self, record: DecisionRecord) -> None:
        """Called after the scheduling layer executed the decision of an epoch."""

    def end_episode(self) -> None:
        """Called when the allocation cycle is complete (or the model stops)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


_REGISTRY: dict[str, Callable[..., Policy]] = {}
#: ``package.module:ClassName`` -> the class, once imported (not registered: not listed by name).
_SPECS: dict[str, type] = {}

#: The entry-point group through which an installed package adds policies (name = policy name,
#: value = ``module:Class``).
ENTRY_POINT_GROUP = "rmfs_agents.policies"
#: The policies that need torch (an extra), and the module that registers them.
LEARNING_POLICIES = ("dqn", "improved_dqn")
#: Policies built on a learning policy by default (torch comes through it): ``charge_q``.
ON_LEARNERS = ("charge_q",)
_LEARNING_MODULE = "policies.learning.dqn"
#: How to install torch, the CPU build (a plain ``pip install torch`` on Linux pulls CUDA packages).
TORCH_INSTALL = (
    "pip install -e '.[learn]' --extra-index-url https://download.pytorch.org/whl/cpu "
    "(from the repository root; or: pip install torch --index-url https://download.pytorch.org/whl/cpu)"
)
#: The built-in policy that the message for a learning policy without torch suggests instead.
NO_TORCH_POLICY = "queue_aware"

#: (sys.path, the entry points by name) as last read by :func:`_entry_points`.
_EP_CACHE: tuple[tuple[str, ...], dict[str, Any]] | None = None

_SPEC_RE = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


class PolicyUnavailable(ValueError):
    """A known policy that cannot be built here (a learning policy without torch): says how to fix it."""


class PolicyError(RuntimeError):
    """A plugin policy's own code failed: which policy, in which call; the plugin's exception is the cause.

    Not a ``ValueError``: the user's input was fine, the policy's code broke (``rmfs`` exits with status 4,
    not 2).

    Attributes:
        policy: The policy's name as it was chosen (``"mine"``, ``"pkg.mod:Class"``).
        call: The call that failed: ``"import"``, ``"construction"``, ``"reset()"``, ``"decide()"``,
            ``"observe()"`` or ``"end_episode()"``.
    """

    def __init__(self, message: str, *, policy: str = "", call: str = "") -> None:
        super().__init__(message)
        self.policy = policy
        self.call = call

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across worker processes
        return (_policy_error, (str(self), self.policy, self.call))


def _policy_error(message: str, policy: str, call: str) -> PolicyError:
    return PolicyError(message, policy=policy, call=call)


def _failure(policy: str, call: str, exc: BaseException, source: str = "") -> PolicyError:
    """The :class:`PolicyError` for ``exc`` raised by the policy ``policy`` in ``call``."""
    text = " ".join(str(exc).split())
    what = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    if isinstance(exc, SystemExit):
        what = f"SystemExit({exc.code!r}): the plugin called sys.exit()"
    return PolicyError(
        f"policy {policy!r}{source} failed in its {call}: {what}. This is an error in the policy's code, not "
        "in your input",
        policy=policy,
        call=call,
    )


#: The hooks of a plugin policy whose exceptions become :class:`PolicyError`.
_GUARDED_CALLS = ("reset", "decide", "observe", "end_episode")


class _Guard:
    """A plugin policy's hook that turns the plugin's exceptions into :class:`PolicyError`.

    Set as an instance attribute (the plugin's class is left as it is); picklable and deep-copyable with
    its policy (it holds the policy, not a bound method).
    """

    def __init__(self, owner: Any, method: str, label: str, inner: Any = None) -> None:
        self.owner, self.method, self.label, self.inner = owner, method, label, inner

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        func = self.inner or getattr(type(self.owner), self.method).__get__(self.owner)
        try:
            return func(*args, **kwargs)
        except PolicyError:
            raise
        except (Exception, SystemExit) as exc:  # KeyboardInterrupt stays the user's Ctrl-C
            raise _failure(self.label, f"{self.method}()", exc) from exc

    def __repr__(self) -> str:
        return f"<guarded {self.method} of {self.owner!r}>"


def is_plugin(factory: Any) -> bool:
    """Whether the policy class (or factory) ``factory`` is a plugin: defined outside this package."""
    module = getattr(factory, "__module__", None) or ""
    return not (module == "policies" or module.startswith("policies."))


def _guard(policy: Any, label: str) -> None:
    """Wrap the hooks of the plugin policy ``policy`` in :class:`_Guard` (a policy with slots is left)."""
    for method in _GUARDED_CALLS:
        if not callable(getattr(policy, method, None)):
            continue
        inner = vars(policy).get(method) if hasattr(policy, "__dict__") else None
        with contextlib.suppress(AttributeError, TypeError):
            setattr(policy, method, _Guard(policy, method, label, inner))


def register_policy(name: str) -> Callable[[Callable[..., Policy]], Callable[..., Policy]]:
    """Class decorator: make a policy constructible by ``name``."""

    def deco(factory: Callable[..., Policy]) -> Callable[..., Policy]:
        if name in _REGISTRY and _REGISTRY[name] is not factory:
            raise ValueError(f"policy name {name!r} is already registered by {_REGISTRY[name]!r}")
        _REGISTRY[name] = factory
        if isinstance(factory, type):
            factory.name = name
        return factory

    return deco


def is_policy_spec(name: object) -> bool:
    """Whether ``name`` has the ``package.module:ClassName`` form (checks the text only, imports nothing)."""
    return isinstance(name, str) and _SPEC_RE.match(name) is not None


#: Built-in policies that simulate copies of the model at every epoch (slow by design: measurement tools).
PLANNING_POLICIES = ("rollout",)


def registered_policies(planners: bool = True) -> list[str]:
    """Names of all policies: the built-in ones and those of installed plugins (entry points), sorted.

    ``package.module:ClassName`` policies are not listed (they have no name until they are used).

    Args:
        planners: Include :data:`PLANNING_POLICIES`. The stress runs and the random-warehouse tests,
            which run thousands of cycles, leave them out; the planners have tests of their own.
    """
    _load_builtin()
    names = sorted(set(_REGISTRY) | set(LEARNING_POLICIES) | set(_entry_points()))
    return names if planners else [n for n in names if n not in PLANNING_POLICIES]


def _entry_points() -> dict[str, Any]:
    """The entry points of :data:`ENTRY_POINT_GROUP` by name, built-in names left out (they win).

    Read once per ``sys.path`` (scanning the installed packages costs milliseconds, and every model asks).
    """
    global _EP_CACHE
    key = tuple(sys.path)
    if _EP_CACHE is None or _EP_CACHE[0] != key:
        from importlib.metadata import entry_points

        found: dict[str, Any] = {}
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            found.setdefault(ep.name, ep)  # the first on sys.path wins, as for imports
        _EP_CACHE = (key, found)
    builtin = set(_REGISTRY) | set(LEARNING_POLICIES)
    return {name: ep for name, ep in _EP_CACHE[1].items() if name not in builtin}


def _check_policy_class(obj: Any, what: str) -> type:
    """``obj`` if it is a class with a ``decide`` method, else a ValueError naming ``what``."""
    if not isinstance(obj, type) or not callable(getattr(obj, "decide", None)):
        raise ValueError(
            f"{what} is not a policy: expected a class with a decide(ctx) method (see policies.base.Policy), "
            f"got {obj!r}"
        )
    return obj


def _load_entry_point(ep: Any) -> Callable[..., Policy]:
    """Import the class of a plugin's entry point and register it under the entry point's name."""
    dist = getattr(ep, "dist", None)
    source = f" of the package {dist.name} {dist.version}" if dist is not None else ""
    what = f"policy {ep.name!r}: the entry point {ep.name} = {ep.value} (group {ENTRY_POINT_GROUP}){source}"
    try:
        obj = ep.load()
    except (Exception, SystemExit, KeyboardInterrupt) as exc:  # a broken plugin: which one, whatever broke
        where = (
            f" (the entry point {ep.name} = {ep.value}, group {ENTRY_POINT_GROUP}{source}; fix or uninstall "
            "that package, the built-in policies still work)"
        )
        raise _failure(ep.name, "import", exc, where) from exc
    cls = _check_policy_class(obj, what)
    # A subclass named after the entry point: the plugin's own class (maybe a built-in) is left as it is.
    named = type(cls.__name__, (cls,), {"__doc__": cls.__doc__, "__module__": cls.__module__})
    named.__qualname__ = cls.__qualname__
    return register_policy(ep.name)(named)


def _load_spec(spec: str) -> type:
    """Import ``package.module:ClassName`` and return the class (ValueError naming the value otherwise)."""
    import importlib

    if spec in _SPECS:
        return _SPECS[spec]
    module_name, _, attr = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (module_name == exc.name or module_name.startswith(exc.name + ".")):
            raise ValueError(
                f"policy = {spec!r}: no module named {module_name!r} (install the package that holds it, or "
                "put its folder on PYTHONPATH)"
            ) from None
        raise _failure(spec, "import", exc, f" (the module {module_name!r})") from exc
    except (Exception, SystemExit, KeyboardInterrupt) as exc:  # the plugin's own module raised on import
        raise _failure(spec, "import", exc, f" (the module {module_name!r})") from exc
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policy = {spec!r}: the module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    _SPECS[spec] = _check_policy_class(obj, f"policy = {spec!r}")
    return _SPECS[spec]


def _factory(name: str) -> Callable[..., Policy]:
    """The class or factory that builds the policy ``name`` (a built-in, plugin or ``module:Class`` name).

    Raises:
        ValueError: ``name`` is unknown (the message lists the known names) or its plugin cannot be
            loaded (the message names the entry point or the module).
    """
    _load_builtin(learning=name in LEARNING_POLICIES)
    if isinstance(name, str):
        if name in _REGISTRY:
            return _REGISTRY[name]
        ep = _entry_points().get(name)
        if ep is not None:
            return _load_entry_point(ep)
        if is_policy_spec(name):
            return _load_spec(name)
    known = registered_policies()
    close = difflib.get_close_matches(name, known, n=1) if isinstance(name, str) else []
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(
        f"policy: unknown policy {name!r}{hint}; known policies: {', '.join(known)}; or name a class of "
        "your own as package.module:ClassName"
    )


def policy_summary(name: str) -> str:
    """The first line of the docstring of the policy registered as ``name`` ("" if it has none).

    Raises:
        ValueError: ``name`` is not registered.
    """
    doc = (_factory(name).__doc__ or "").strip()
    return doc.splitlines()[0].strip() if doc else ""


def policy_parameters(name: str) -> frozenset[str] | None:
    """The keyword arguments the policy registered as ``name`` accepts (``None``: any, it cannot be told).

    A class whose ``__init__`` takes ``**kwargs`` is followed up its base classes, as long as each passes
    its ``**kwargs`` on (the usual ``super().__init__(**kwargs)``).

    Raises:
        ValueError: ``name`` is not registered.
    """
    import inspect

    factory = _factory(name)
    targets = (
        [c.__init__ for c in factory.__mro__ if "__init__" in vars(c)]
        if isinstance(factory, type)
        else [factory]
    )
    names: set[str] = set()
    for func in targets:
        if func is object.__init__:
            break
        try:
            sig = inspect.signature(func)
        except (TypeError, ValueError):
            return None
        params = list(sig.parameters.values())
        if isinstance(factory, type) and params and params[0].name == "self":
            params = params[1:]
        names |= {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            return frozenset(names)
    return None if not isinstance(factory, type) else frozenset(names)


def check_policy_kwargs(name: str, kwargs: dict[str, Any], field: str = "policy_kwargs") -> None:
    """Refuse keyword arguments that the policy registered as ``name`` does not take.

    Args:
        name: A registered policy name.
        kwargs: The keyword arguments (``config.policy_kwargs``, plus ``checkpoint`` if one is given).
        field: How to name them in the message.

    Raises:
        ValueError: ``name`` is unknown, or a key is not one of the policy's parameters; the message names
            the key, its value and the parameters the policy takes.
    """
    accepted = policy_parameters(name)
    if accepted is None:
        return
    unknown = [k for k in kwargs if k not in accepted]
    if unknown:
        takes = ", ".join(sorted(accepted)) or "none"
        k = unknown[0]
        raise ValueError(
            f"{field}.{k} = {kwargs[k]!r}: policy {name!r} takes no argument {k!r} (it takes: {takes})"
        )


def make_policy(name: str, **kwargs: Any) -> Policy:
    """Build the policy ``name``: a registered name, a plugin's entry-point name or ``package.module:Class``.

    A policy whose class gives it no ``name`` of its own is named ``name`` (the KPI summary shows it).

    Raises:
        ValueError: ``name`` is unknown (the message lists the known names), its plugin is not a policy, a
            keyword argument is not one the policy takes, or the policy refuses its arguments' types.
            :class:`PolicyUnavailable` (a ``ValueError``): a learning policy without torch, with the install
            command.
        PolicyError: A plugin failed while it was imported or constructed (its exception is the cause);
            the returned plugin policy raises it, too, when its ``reset``, ``decide``, ``observe`` or
            ``end_episode`` fails.
    """
    factory = _factory(name)
    check_policy_kwargs(name, kwargs)
    if name in LEARNING_POLICIES and kwargs.get("checkpoint") is not None:
        _check_checkpoint_algo(name, kwargs["checkpoint"])
    plugin = is_plugin(factory)
    try:
        policy = factory(**kwargs)
    except TypeError as exc:  # a wrongly typed argument: name the policy and the arguments
        if plugin and not kwargs:
            raise _failure(name, "construction", exc) from exc
        raise ValueError(f"policy {name!r}: policy_kwargs {kwargs!r} are refused: {exc}") from None
    except PolicyUnavailable:
        raise
    except (Exception, SystemExit, KeyboardInterrupt) as exc:
        if not plugin:
            raise
        if kwargs and isinstance(exc, ValueError):  # it refuses the values it was given
            raise ValueError(
                f"policy {name!r}: policy_kwargs {kwargs!r} are refused: {' '.join(str(exc).split())}"
            ) from None
        raise _failure(name, "construction", exc) from exc
    if getattr(policy, "name", BasePolicy.name) == BasePolicy.name:  # a plugin class that names nothing
        with contextlib.suppress(AttributeError):  # a read-only name: keep what the class says
            policy.name = name
    if plugin:
        _guard(policy, name)
    return policy


def _check_checkpoint_algo(name: str, checkpoint: Any) -> None:
    """Refuse a checkpoint of the other learning policy (``--policy dqn`` with an improved-DQN one)."""
    import importlib

    try:
        ckpt = importlib.import_module("policies.learning.checkpoint")
    except ModuleNotFoundError:  # no torch: the policy's stand-in says how to install it
        return
    import os
    import stat

    if isinstance(checkpoint, str | os.PathLike):
        try:
            mode = os.stat(checkpoint).st_mode
        except OSError:
            mode = None  # missing: load_checkpoint says so
        if mode is not None and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            kind = "a named pipe (FIFO)" if stat.S_ISFIFO(mode) else "a device or socket, not a file"
            raise ckpt.CheckpointError(f"checkpoint {str(checkpoint)!r} is {kind}; give a checkpoint file")
    state = ckpt.load_checkpoint(checkpoint)  # a missing or corrupted file is refused here, as by the policy
    ckpt.check_algo(state, name, f"checkpoint {str(checkpoint)!r}")


def _needs_torch(name: str, summary: str) -> Callable[..., Policy]:
    """A stand-in factory for the learning policy ``name`` when torch is not installed."""

    def factory(**kwargs: Any) -> Policy:
        raise PolicyUnavailable(
            f"policy {name!r} needs torch, which is not installed. Install the CPU build: {TORCH_INSTALL}. "
            f"Or choose a policy that needs no torch, e.g. --policy {NO_TORCH_POLICY} (see 'rmfs policies')"
        )

    factory.__doc__ = f"{summary} [needs torch: pip install -e '.[learn]']"
    factory.__name__ = f"{name}_needs_torch"
    return factory


_LEARNING_SUMMARIES = {
    "dqn": "Original DQN: each robot takes its own argmax (conflicts happen), uniform replay.",
    "improved_dqn": (
        "Improved DQN: shared utilitarian selection + prioritized replay (ablations via the training config)."
    ),
}


def _load_builtin(learning: bool = False) -> None:
    """Import the modules that register the built-in policies (lazy, to keep torch off the import path).

    The learning policies' module (it imports torch, seconds of start-up) is imported only when
    ``learning`` is set, i.e. when a learning policy is looked up by name; their names are listed
    without it. Without torch, :data:`LEARNING_POLICIES` get stand-ins that raise :class:`PolicyUnavailable`.
    """
    import importlib

    mods = (
        "policies.heuristics",
        "policies.queue_aware",
        "policies.market.market",
        "policies.ssi",
        "policies.rollout",
        "policies.learning.formula",
        "policies.learning.charge_q",
    )
    for mod in (*mods, _LEARNING_MODULE) if learning else mods:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:  # a module not written yet must not break the others
            missing = exc.name or ""
            if mod == _LEARNING_MODULE and (missing == "torch" or missing.startswith("torch.")):
                for name in LEARNING_POLICIES:
                    _REGISTRY.setdefault(name, _needs_torch(name, _LEARNING_SUMMARIES[name]))
            elif missing != mod:
                raise
