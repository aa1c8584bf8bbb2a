"""A Griffe extension for the API reference: ``from .geodesic import geodesic`` means the
function.

Griffe, which mkdocstrings uses to read the package without importing it, does not tell a
submodule from an imported name of the same name and keeps the submodule
(https://github.com/mkdocstrings/griffe/issues/124), so ``::: torchmanifold.geodesic`` would render
the module ``torchmanifold.planning.geodesic``. At run time the import rebinds the name to the
function. This extension does the same for the package's top-level names: an alias whose target
is a module holding a member of the alias's own name is pointed at that member, and one whose
target module does not define it (``planning/__init__.py``: ``from .api import geodesic`` beside
the submodule ``planning.geodesic``) at the sibling module's definition.
"""
from __future__ import annotations

import griffe


class SameNameImports(griffe.Extension):
    """Retarget top-level aliases ``name -> module name`` to ``module.name``."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        for name, member in list(pkg.members.items()):
            if not member.is_alias:
                continue
            try:
                target = member.final_target
            except (griffe.AliasResolutionError, griffe.CyclicAliasError):
                continue
            if not target.is_module:
                continue
            found = _defined(target, name)
            if found is not None:
                pkg.set_member(name, griffe.Alias(name, found, parent=pkg,
                                                  lineno=member.lineno,
                                                  endlineno=member.endlineno))


def _defined(module: griffe.Module, name: str):
    """``module.name``, else the ``name`` defined (not imported) by a sibling module: the
    subpackage imported it from there (``planning/__init__.py``: ``from .api import geodesic``,
    beside the submodule ``planning.geodesic``)."""
    if name in module.members:
        return module.members[name]
    parent = module.parent
    for sibling in (parent.modules.values() if parent is not None else ()):
        candidate = sibling.members.get(name)
        if candidate is not None and not candidate.is_alias:
            return candidate
    return None
