"""Non-learning controllers behind one small interface (``Controller``), in one registry.

``jedp evaluate --controller NAME`` runs any of them through the same 10,000-step sequence as a trained
policy; ``jedp rollout --policy NAME`` runs a few episodes and draws them. To add one, subclass
``Controller`` in a module here, decorate it with ``@register_controller("name")`` and import it below.
"""

from jedp.controllers import model_less, random_policy, resolved_rate  # noqa: F401  (each module registers itself)
from jedp.controllers.base import CONTROLLERS, Controller, make_controller, register_controller

__all__ = ["CONTROLLERS", "Controller", "make_controller", "register_controller"]
