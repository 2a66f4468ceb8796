"""Emulated fleet configs (``field sim``): a sim_hw scenario plus one robot config each.

Validated like a robot's launch config (``field.config``): unknown keys are errors and
every problem is a ``ConfigError`` naming the file, the key, the problem and the fix.
On top of each robot's own checks, the fleet's links must be mutual, use one rule at
both ends, and keep HS-CF off cycles (ddf-math §8).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, model_validator

from field.config import FusionRule, Positive, RobotConfig, Section, load
from field.topology import edges_on_cycles


class FleetConfig(Section):
    """An emulated fleet: a sim_hw scenario plus one robot config per robot."""

    scenario: str | None = None
    speed: Annotated[float, Field(ge=0.0)] | None = None
    duration_s: Positive | None = None
    robots: Annotated[list[RobotConfig], Field(min_length=1)]
    #: the robots reach each other (and sim_hw) through one Zenoh router that ``field
    #: sim`` starts (``field router``), as Zenoh clients, instead of a peer mesh
    router: bool = False

    @model_validator(mode="after")
    def _links_are_mutual(self) -> FleetConfig:
        by_id = {r.id: r for r in self.robots}
        for r in self.robots:
            for n in r.neighbours:
                if n.id not in by_id:
                    raise ValueError(
                        f"robot '{r.id}' names unknown neighbour '{n.id}'; "
                        f"fix: use one of {sorted(by_id)}"
                    )
                back = {m.id: m for m in by_id[n.id].neighbours}
                if r.id not in back:
                    raise ValueError(
                        f"link {r.id}->{n.id} is one-way; fix: add '{r.id}' to the "
                        f"neighbours of '{n.id}'"
                    )
                if back[r.id].rule != n.rule:
                    raise ValueError(
                        f"link {r.id}<->{n.id} uses different rules at its two ends; "
                        f"fix: use the same rule on both"
                    )
        cyclic = edges_on_cycles(self.links())
        for r in self.robots:
            for n in r.neighbours:
                if n.rule is FusionRule.HS_CF and tuple(sorted((r.id, n.id))) in cyclic:
                    raise ValueError(
                        f"link {r.id}<->{n.id} uses hs_cf but lies on a cycle of the fleet's "
                        f"links, where a channel filter double counts; fix: use rule: hs_ci"
                    )
        return self

    def links(self) -> set[tuple[str, str]]:
        """Undirected links, each as a sorted (a, b) pair."""
        return {(min(r.id, n.id), max(r.id, n.id)) for r in self.robots for n in r.neighbours}


def load_fleet_config(path: str | Path) -> FleetConfig:
    """Read and validate an emulated fleet config (scenario + robots)."""
    return load(FleetConfig, path)
