"""Package names that load their module on first access (a light ``import torchmanifold``)."""
from __future__ import annotations

from importlib import import_module
from typing import Callable, Mapping


def lazy_names(package: str, names: Mapping[str, str], namespace: dict,
               public: list[str]) -> tuple[Callable, Callable]:
    """A module ``__getattr__`` and ``__dir__`` for names imported on first use.

    Args:
        package: the package's ``__name__``; names: name -> relative module (``".train"``);
        namespace: the package's ``globals()`` (a loaded name is cached there);
        public: its ``__all__``.

    Returns:
        (``__getattr__``, ``__dir__``) to assign at the package's top level.
    """
    def __getattr__(name: str):
        if name in names:
            value = getattr(import_module(names[name], package), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(namespace) | set(public))

    return __getattr__, __dir__
