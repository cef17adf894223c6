"""``oracle=drifting``: answers as one table oracle, then, after a number of queries
to it, as another (a panel of one drifting member: :mod:`tsc.oracles.panel`)."""

from __future__ import annotations

from dataclasses import dataclass

from tsc.oracles import Oracle, PanelSpec
from tsc.oracles.panel import DriftConfig, members_label


@dataclass
class DriftingConfig(DriftConfig):
    """A drifting oracle: as ``first`` for its first ``after`` training queries, then as ``then``."""

    name: str = "drifting"


class Drifting(Oracle):
    name = "drifting"
    schema = DriftingConfig
    native = True
    version = 2  # 2: a copy whose episode ended counts no query towards its trust

    def panel(self, cfg: DriftingConfig) -> PanelSpec:
        return PanelSpec(("drifting",), horizon=cfg.horizon, decline=cfg.decline, memory=cfg.memory,
                         drift=(cfg.first, cfg.then, cfg.after))

    def label(self, cfg: DriftingConfig) -> str:
        return members_label(("drifting",), cfg) + (" declining" if cfg.decline else "")


ORACLE = Drifting()
