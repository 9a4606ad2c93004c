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
"""

from __future__ import annotations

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
    """

    name: str = "base"
    #: Whether the policy learns from :meth:`observe` (training mode).
    learning: bool = False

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


def registered_policies() -> list[str]:
    """Names of all registered policies, sorted."""
    _load_builtin()
    return sorted(_REGISTRY)


def _factory(name: str) -> Callable[..., Policy]:
    _load_builtin()
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"policy: unknown policy {name!r}; known policies: {', '.join(sorted(_REGISTRY))}"
        ) from None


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
    """Build the policy registered as ``name``.

    Raises:
        ValueError: ``name`` is not registered (the message lists the known names), a keyword argument is
            not one the policy takes, or the policy refuses its arguments' types.
    """
    factory = _factory(name)
    check_policy_kwargs(name, kwargs)
    try:
        return factory(**kwargs)
    except TypeError as exc:  # a wrongly typed argument: name the policy and the arguments
        raise ValueError(f"policy {name!r}: policy_kwargs {kwargs!r} are refused: {exc}") from None


def _load_builtin() -> None:
    """Import the modules that register the built-in policies (lazy, to keep torch off the import path)."""
    import importlib

    for mod in (
        "policies.heuristics",
        "policies.queue_aware",
        "policies.market",
        "policies.ssi",
        "policies.dqn",
    ):
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:  # a module not written yet must not break the others
            if exc.name != mod:
                raise
