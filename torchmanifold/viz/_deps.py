"""The optional packages of the viewer (the ``viz`` extra), imported on first use."""
from __future__ import annotations

from torchmanifold._extras import require

HINT = ' (from a source checkout: pip install -e ".[viz]")'


def need(module: str, what: str = "the viewer (torchmanifold.viz)"):
    """Import ``module`` of the ``viz`` extra.

    Raises:
        MissingExtraError: it is not installed; the message names ``pip install -e ".[viz]"``.
    """
    return require(module, what, HINT)
