"""frictwin components: every model of the paper, declared once (see components/core/).

Each module in this package that binds ``COMPONENT`` is a model; adding a model is adding
a module. ``stepper("Pendulum", "plant")`` is a Python instance of one.
"""

from __future__ import annotations

import importlib
import pkgutil
from functools import cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from components.core.declare import Component
    from components.core.stepper import Stepper


@cache
def all_components() -> dict[str, Component]:
    """Every declared component by model name, in module order."""
    from components.core.declare import Component

    found: dict[str, Component] = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.ispkg:
            continue
        component = getattr(importlib.import_module(f"{__name__}.{info.name}"), "COMPONENT", None)
        if isinstance(component, Component):
            component.validate()
            found[component.name] = component
    return found


def load(name: str) -> Component:
    """The component with this model name; KeyError lists the known ones."""
    components = all_components()
    if name not in components:
        raise KeyError(f"unknown model {name!r}; known: {', '.join(components)}")
    return components[name]


def stepper(model: str, name: str = "instance") -> Stepper:
    """A new Python instance of the model (components/core/stepper.py)."""
    from components.core.stepper import Stepper

    return Stepper(load(model), name)
