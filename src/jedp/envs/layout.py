"""Observation and action layouts: names -> slices, and the action limit, defined once.

A layout belongs to an env variant (``EndoscopeEnv.layout``); code outside ``envs/`` asks the env for its
layout instead of typing sizes and slices.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObservationLayout:
    """Named groups of a flat observation vector, in order."""

    groups: tuple[tuple[str, tuple[str, ...]], ...]
    """(group name, the names of its entries), in observation order."""

    @functools.cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(n for _, names in self.groups for n in names)

    @functools.cached_property
    def dim(self) -> int:
        return len(self.names)  # cached: every observation asks for it

    def slice(self, group: str) -> slice:
        """The slice of ``group`` in the observation vector."""
        start = 0
        for name, names in self.groups:
            if name == group:
                return slice(start, start + len(names))
            start += len(names)
        raise KeyError(f"no observation group {group!r}; have {[g for g, _ in self.groups]}")


#: The paper's 15-D state, with the tip position measured from the target (see ``EndoscopeEnv``).
OBS_LAYOUT = ObservationLayout(
    (
        ("tip", ("tip_minus_target_x_mm", "tip_minus_target_y_mm", "tip_minus_target_z_mm")),
        ("tip_velocity", ("tip_vx_mm_s", "tip_vy_mm_s", "tip_vz_mm_s")),
        ("actuation", ("C1_mm", "C2_mm", "C3_mm", "C4_mm", "M_mm")),
        ("contact_force", ("contact_fx_n", "contact_fy_n", "contact_fz_n")),
        ("contact_flag", ("contact_flag",)),
    )
)
#: The paper-literal 18-D state (``EndoscopeEnv(observation="absolute")``): the absolute tip position and the
#: target's position in world coordinates, then the same 12 entries as ``OBS_LAYOUT``.
ABSOLUTE_OBS_LAYOUT = ObservationLayout(
    (
        ("tip", ("tip_x_mm", "tip_y_mm", "tip_z_mm")),
        ("target", ("target_x_mm", "target_y_mm", "target_z_mm")),
        *OBS_LAYOUT.groups[1:],
    )
)
#: ``EndoscopeEnv``'s ``observation`` option -> its layout (``"relative"``, the default, is ``OBS_LAYOUT``).
OBSERVATION_LAYOUTS = {"relative": OBS_LAYOUT, "absolute": ABSOLUTE_OBS_LAYOUT}
#: The contact entries (force and flag), which collision-free probes cannot observe.
CONTACT_GROUPS = ("contact_force", "contact_flag")

ACTION_NAMES = ("C1", "C2", "C3", "C4", "M")
ACT_DIM = len(ACTION_NAMES)
#: Actions are increments in [-ACTION_LIMIT, ACTION_LIMIT] per DOF.
ACTION_LIMIT = 0.4


def clip_action(action: np.ndarray) -> np.ndarray:
    """An action clipped into the box, as float32 (what controllers hand to ``step``)."""
    return np.clip(action, -ACTION_LIMIT, ACTION_LIMIT).astype(np.float32)
