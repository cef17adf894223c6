"""A domain of one module, the README's "Adding a domain" example.

The black box accepts the letters of ``pattern`` in turn, forever; the control has
one state and must learn the pattern from its failures. It builds automata, so it
reuses the automata domain's trainer (and its fused loop) and report; a domain with
its own env would subclass :class:`tsc.domains.Domain` and return its own trainer.
"""

from dataclasses import dataclass

from tsc.domains.automata import AutomataDomain
from tsc.scenarios import ScenarioError, parse_scenario


@dataclass
class PatternScenario:
    kind: str = "tests.toy_domain"
    name: str = "pattern"
    pattern: str = "ab"


class PatternDomain(AutomataDomain):
    schema = PatternScenario

    def parse(self, raw, name, where):
        pattern = str(raw.get("pattern", "ab"))
        if not pattern or set(pattern) - {"a", "b"}:
            raise ScenarioError(f"{where}: pattern must be a non-empty string of a and b, got '{pattern}'")
        black_box = {f"e{i}": {letter: f"e{(i + 1) % len(pattern)}"} for i, letter in enumerate(pattern)}
        return parse_scenario({"actions": ["a", "b"], "control": {"initial": "g", "transitions": {"g": {"a": "g", "b": "g"}}},
                               "black_box": {"initial": "e0", "transitions": black_box}}, name=name, where=where)


DOMAIN = PatternDomain()
