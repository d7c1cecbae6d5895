"""The study's evaluation conditions in the training anatomy, each defined once: Table I and Table II.

The keys are those of ``jedp/data/paper_values.json`` and of the results; the study passes these
definitions to the report through its info, so titles and YM are written nowhere else.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from jedp.sim.robot import RobotConfig

#: The robot's Young's modulus (Pa) where a condition leaves it alone (the env's default robot).
ROBOT_E: float = RobotConfig.young_modulus


@dataclass(frozen=True)
class Condition:
    """One evaluation setting of the trained policies (always on targetlist_B)."""

    key: str
    """Name in the results, in ``state.json``'s stage keys and in ``paper_values.json``."""
    title: str
    """Heading of its table in the report."""
    env_kwargs: Mapping[str, float] = field(default_factory=dict)
    """Overrides passed to ``evaluate_run``: ``young_modulus``, ``peristalsis_scale``,
    ``tissue_young_modulus``."""

    @property
    def young_modulus(self) -> float:
        """The robot's Young's modulus under this condition (the YM column of the tables)."""
        return float(self.env_kwargs.get("young_modulus", ROBOT_E))

    def to_dict(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "title": self.title,
            "env_kwargs": dict(self.env_kwargs),
            "young_modulus": self.young_modulus,
        }


TABLE1 = Condition("table1", "training environment, targetlist_B")
#: Table II. "Altered tissue": the stomach wall at half its stiffness (3000 -> 1500 Pa). The paper does not
#: say whether its robot-E rows also had doubled peristalsis; we vary one factor at a time.
TABLE2: tuple[Condition, ...] = (
    Condition(
        "peristalsis_x2_altered_tissue",
        "doubled peristalsis, stomach wall E 3000 -> 1500 Pa",
        {"peristalsis_scale": 2.0, "tissue_young_modulus": 1500.0},
    ),
    Condition("robot_E_10000", "robot E = 10000", {"young_modulus": 10000.0}),
    Condition("robot_E_25000", "robot E = 25000", {"young_modulus": 25000.0}),
)
