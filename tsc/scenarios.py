"""Shared automata scenarios: parsing, validation and torch transition tables.

A scenario file (``conf/scenario/*.yaml``, schema in the README) names a shared
action alphabet and two automata, the control's and the black box's. Everything is
checked at start-up so a typo fails with the file and the entry that is wrong,
instead of as an index error deep inside training.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import torch
import yaml

from tsc.files import read_text


class ScenarioError(ValueError):
    """A scenario definition that cannot describe a shared automaton."""


MAX_VALUES = 1_000_000  # a YAML file's values with its aliases expanded (2000 states: ~10^4)
PLAIN_TAGS = frozenset(yaml.SafeLoader.yaml_constructors)  # what a safe YAML reader makes: no Python objects


def _expanded_size(root: yaml.Node) -> int:
    """How many values a YAML node graph holds once its aliases are expanded: an
    alias is one shared node, so each node is counted once, with memory."""
    sizes: dict[int, int] = {}

    def size(node: yaml.Node) -> int:
        if id(node) not in sizes:
            children = [n for pair in node.value for n in pair] if isinstance(node, yaml.MappingNode) else (
                node.value if isinstance(node, yaml.SequenceNode) else [])
            sizes[id(node)] = 1 + sum(size(child) for child in children)
        return sizes[id(node)]

    return size(root)


def _check_nodes(root: yaml.Node, where: str) -> None:
    """Each mapping of a YAML node graph names each key once (YAML readers keep the
    last of two equal keys, and merge ``1`` with ``"1"``, silently), and no node is
    tagged as anything but a plain value (``!!python/object`` and the like)."""
    seen_nodes: set[int] = set()

    def walk(node: yaml.Node, entry: str) -> None:
        if id(node) in seen_nodes:
            return
        seen_nodes.add(id(node))
        if node.tag not in PLAIN_TAGS:
            raise ScenarioError(f"{where}, line {node.start_mark.line + 1}: {entry or 'the file'} is tagged "
                                f"{node.tag}, which is not a plain YAML value; tsc's config files hold plain values "
                                "only")
        if isinstance(node, yaml.SequenceNode):
            for i, child in enumerate(node.value):
                walk(child, f"{entry}[{i}]")
        if not isinstance(node, yaml.MappingNode):
            return
        keys: dict[str, yaml.Node] = {}
        for key, value in node.value:
            walk(key, entry)
            name = str(key.value)
            at = f"{entry}.{name}" if entry else name
            if name in keys:
                same = keys[name].tag == key.tag
                raise ScenarioError(f"{where}, line {key.start_mark.line + 1}: " + (
                    f"'{at}' is given twice (also on line {keys[name].start_mark.line + 1})" if same else
                    f"'{at}' is given as {name} and as '{name}' (line {keys[name].start_mark.line + 1}), which YAML "
                    "merges into one key; write one of them"))
            keys[name] = key
            walk(value, at)

    walk(root, "")


def checked_yaml(path: str | Path, what: str = "config file") -> str:
    """The text of a YAML file, once it is known that any YAML reader reads it as
    written and in bounded time: a regular file (a FIFO would block), valid YAML, a
    mapping, no equal keys in a mapping, plain values only, aliases expanding to at most
    :data:`MAX_VALUES` values (a "billion laughs"). Every YAML file tsc or Hydra reads
    passes here first (:mod:`tsc.configstore`); a refusal is one line naming file and entry."""
    where = f"{what} '{path}'"
    try:
        text = read_text(path)
        root = yaml.compose(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))  # libyaml's, where built
    except yaml.MarkedYAMLError as err:
        line = f", line {err.problem_mark.line + 1}" if err.problem_mark else ""
        raise ScenarioError(f"{where}{line}: not valid YAML: {err.problem}") from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ScenarioError(f"{where}: cannot be read: {err}") from None
    if root is None:
        return text
    if not isinstance(root, yaml.MappingNode):
        raise ScenarioError(f"{where}: must be a mapping of fields (actions:, control:, black_box:, ...), "
                            f"not a {'list' if isinstance(root, yaml.SequenceNode) else 'single value'}")
    if _expanded_size(root) > MAX_VALUES:
        raise ScenarioError(f"{where}: its aliases (*name) expand to more than {MAX_VALUES:,} values; "
                            "write it out without nested aliases")
    _check_nodes(root, where)
    return text


def read_yaml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """A YAML file's mapping, read as :func:`checked_yaml` allows."""
    return yaml.safe_load(checked_yaml(path, what)) or {}


def check_scenario_file(path: str | Path) -> None:
    """Refuse a scenario file that a YAML reader would read wrongly or never finish
    reading (:func:`checked_yaml`)."""
    checked_yaml(path, "scenario file")


@dataclass(frozen=True)
class Automaton:
    """States, initial state and partial transition function over shared actions."""

    states: tuple[str, ...]
    initial: str
    transitions: Mapping[str, Mapping[str, str]]

    def table(self, actions: tuple[str, ...]) -> torch.Tensor:
        """``next[state, action]`` as state indices, ``-1`` where undefined."""
        index = {s: i for i, s in enumerate(self.states)}
        table = torch.full((len(self.states), len(actions)), -1, dtype=torch.long)
        for state, moves in self.transitions.items():
            for action, target in moves.items():
                table[index[state], actions.index(action)] = index[target]
        return table


@dataclass(frozen=True)
class SharedAutomata:
    """The agreement-protocol system (docs: model.md): a control and a black box."""

    name: str
    actions: tuple[str, ...]
    control: Automaton
    black_box: Automaton

    @property
    def control_next(self) -> torch.Tensor:
        return self.control.table(self.actions)

    @property
    def black_box_next(self) -> torch.Tensor:
        return self.black_box.table(self.actions)


def random_automata(n_control: int, n_black_box: int, seed: int = 0, actions: tuple[str, ...] = ("a", "b", "c"),
                    enabled: float = 0.6) -> SharedAutomata:
    """Random shared automata (for tests and benchmarks of large scenarios): each state
    enables each action with probability ``enabled`` (at least one), each to a
    uniformly drawn state; the control's states ``g0 ..``, the black box's ``e0 ..``."""
    gen = torch.Generator().manual_seed(seed)

    def automaton(n: int, prefix: str) -> Automaton:
        states = tuple(f"{prefix}{i}" for i in range(n))
        on = torch.rand(n, len(actions), generator=gen) < enabled
        on[torch.arange(n), torch.randint(len(actions), (n,), generator=gen)] = True
        targets = torch.randint(n, (n, len(actions)), generator=gen).tolist()
        moves = {s: {a: states[t] for a, t, ok in zip(actions, targets[i], on[i].tolist()) if ok}
                 for i, s in enumerate(states)}
        return Automaton(states, states[0], moves)

    return SharedAutomata("random", tuple(actions), automaton(n_control, "g"), automaton(n_black_box, "e"))


def _enabled_lists(table: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per state, its enabled actions first (in alphabet order) and how many there are."""
    enabled = table >= 0
    order = torch.argsort((~enabled).to(torch.int8), dim=-1, stable=True)
    return order, enabled.sum(-1).to(torch.float32)


@dataclass(frozen=True)
class AgreementTables:
    """What one step of the agreement protocol reads, per state:
    ``*_next[state, action]`` (-1: not enabled), the control's enabled mask, and
    each side's enabled actions listed first with their count (for uniform draws).
    The TorchRL env and the fused loop both step from these."""

    control_next: torch.Tensor
    black_box_next: torch.Tensor
    control_mask: torch.Tensor
    control_enabled: torch.Tensor
    control_count: torch.Tensor
    black_box_enabled: torch.Tensor
    black_box_count: torch.Tensor

    @classmethod
    def of(cls, scenario: SharedAutomata) -> "AgreementTables":
        control_next, black_box_next = scenario.control_next, scenario.black_box_next
        control_enabled, control_count = _enabled_lists(control_next)
        black_box_enabled, black_box_count = _enabled_lists(black_box_next)
        return cls(control_next, black_box_next, control_next >= 0, control_enabled, control_count,
                   black_box_enabled, black_box_count)


def _parse_automaton(raw: Any, role: str, actions: tuple[str, ...], where: str) -> Automaton:
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{where}: '{role}' must be a mapping with 'initial' and 'transitions'")
    if "transitions" not in raw or not isinstance(raw["transitions"], Mapping) or not raw["transitions"]:
        raise ScenarioError(f"{where}: '{role}.transitions' is missing or empty")
    if "initial" not in raw or raw["initial"] is None:
        raise ScenarioError(f"{where}: '{role}.initial' is missing; name the state the {role} starts in")
    for state, moves in raw["transitions"].items():
        if moves is not None and not isinstance(moves, Mapping):
            raise ScenarioError(f"{where}: '{role}.transitions.{state}' must map actions to states "
                                f"({{action: state, ...}}), got {list(moves) if isinstance(moves, (list, tuple)) else moves!r}")
    transitions = {str(s): dict(m or {}) for s, m in raw["transitions"].items()}
    targets = {str(t) for moves in transitions.values() for t in moves.values()}
    states = tuple(transitions) + tuple(sorted(targets - set(transitions)))
    for state in states:
        moves = transitions.get(state, {})
        if not moves:
            raise ScenarioError(
                f"{where}: {role} state '{state}' has no enabled action "
                f"(every state needs at least one outgoing transition)"
            )
        for action, target in moves.items():
            if str(action) not in actions:
                raise ScenarioError(
                    f"{where}: {role} transition {state} -{action}-> {target} uses unknown action "
                    f"'{action}'; declared actions are {list(actions)}"
                )
    initial = str(raw["initial"])
    if initial not in states:
        raise ScenarioError(f"{where}: {role} initial state '{initial}' is not a state of the {role} ({list(states)})")
    clean = {s: {str(a): str(t) for a, t in transitions[s].items()} for s in states}
    return Automaton(states=states, initial=initial, transitions=clean)


def parse_scenario(raw: Mapping[str, Any], name: str = "scenario", where: str | None = None) -> SharedAutomata:
    """Validate a scenario mapping (a YAML file's content) into a :class:`SharedAutomata`."""
    where = where or name
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{where}: a scenario must be a mapping of fields (actions:, control:, black_box:), "
                            f"got {type(raw).__name__}")
    if raw.get("kind", "automata") != "automata":
        raise ScenarioError(f"{where}: kind '{raw.get('kind')}' is not an automata scenario")
    actions = raw.get("actions")
    if not actions or not isinstance(actions, (list, tuple)):
        raise ScenarioError(f"{where}: 'actions' must be a non-empty list of action names")
    actions = tuple(str(a) for a in actions)
    if len(set(actions)) != len(actions):
        raise ScenarioError(f"{where}: 'actions' lists an action twice: {list(actions)}")
    for role in ("control", "black_box"):
        if role not in raw:
            raise ScenarioError(f"{where}: the '{role}' automaton is missing")
    control = _parse_automaton(raw["control"], "control", actions, where)
    black_box = _parse_automaton(raw["black_box"], "black_box", actions, where)
    return SharedAutomata(name=name, actions=actions, control=control, black_box=black_box)


@dataclass(frozen=True)
class ScenarioUnion:
    """Several scenarios over one action alphabet as one disjoint union, so runs of
    different use cases can share a batch: scenario ``k``'s states are renamed
    ``<name>:<state>`` and start at ``control_offset[k]`` / ``black_box_offset[k]``."""

    union: SharedAutomata
    parts: tuple[SharedAutomata, ...]
    control_offset: tuple[int, ...]
    black_box_offset: tuple[int, ...]

    @classmethod
    def of(cls, parts: list[SharedAutomata]) -> "ScenarioUnion":
        actions = parts[0].actions
        if any(p.actions != actions for p in parts):
            raise ScenarioError("scenarios batched together must share one action alphabet")
        names = [p.name for p in parts]
        if len(set(names)) != len(names):
            raise ScenarioError(f"scenarios batched together need distinct names, got {names}")

        def join(role: str) -> tuple[Automaton, tuple[int, ...]]:
            states, transitions, offsets = [], {}, []
            for p in parts:
                automaton = getattr(p, role)
                offsets.append(len(states))
                states += [f"{p.name}:{s}" for s in automaton.states]
                for s, moves in automaton.transitions.items():
                    transitions[f"{p.name}:{s}"] = {a: f"{p.name}:{t}" for a, t in moves.items()}
            return Automaton(tuple(states), states[0], transitions), tuple(offsets)

        control, control_offset = join("control")
        black_box, black_box_offset = join("black_box")
        union = SharedAutomata("+".join(names), actions, control, black_box)
        return cls(union, tuple(parts), control_offset, black_box_offset)

    def initial_states(self) -> tuple[list[int], list[int]]:
        """Each part's initial control and black-box state in the union's numbering."""
        control = [o + p.control.states.index(p.control.initial) for p, o in zip(self.parts, self.control_offset)]
        black_box = [o + p.black_box.states.index(p.black_box.initial) for p, o in zip(self.parts, self.black_box_offset)]
        return control, black_box
