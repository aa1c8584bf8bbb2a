"""A Griffe extension for the API reference: ``from .geodesic import geodesic`` means the
function.

Griffe, which mkdocstrings uses to read the package without importing it, does not tell a
submodule from an imported name of the same name and keeps the submodule
(https://github.com/mkdocstrings/griffe/issues/124), so ``::: torchmanifold.geodesic`` would render
the module ``torchmanifold.planning.geodesic``. At run time the import rebinds the name to the
function. This extension does the same for the package's top-level names: an alias whose target
is a module holding a member of the alias's own name is pointed at that member.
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
            if target.is_module and name in target.members:
                pkg.set_member(name, griffe.Alias(name, target.members[name], parent=pkg,
                                                  lineno=member.lineno,
                                                  endlineno=member.endlineno))
