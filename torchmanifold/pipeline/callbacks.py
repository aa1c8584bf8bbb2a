"""Lightning callbacks of the training pipeline."""
from __future__ import annotations

import logging

import lightning as L

log = logging.getLogger(__name__)


class ObjectiveProgress(L.Callback):
    """Log the best restart's objective and data error every ``every`` epochs, and at the end.

    The fitting module logs ``train/objective_best`` and ``train/error`` in its own
    ``on_train_epoch_end``, which runs after the callbacks' one; so epoch e's values are read at
    the start of epoch e + 1.

    Args:
        every: epochs between two lines (0: only the final line).
    """

    def __init__(self, every: int = 20):
        if not isinstance(every, int) or every < 0:
            raise ValueError(f"every: expected an integer >= 0, got {every!r}")
        self.every = every

    def _line(self, trainer, epoch: int) -> str | None:
        m = trainer.callback_metrics
        if "train/objective_best" not in m:
            return None
        err = float(m["train/error"]) if "train/error" in m else float("nan")
        best = float(m["train/objective_best"])
        return f"epoch {epoch:4d}: objective {best:.6e}  error {err:.3e}"

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        done = trainer.current_epoch            # epochs finished so far
        if self.every and done > 0 and done % self.every == 0 and trainer.is_global_zero:
            line = self._line(trainer, done)
            if line:
                log.info(line)

    def on_train_end(self, trainer, pl_module) -> None:
        if trainer.is_global_zero:
            line = self._line(trainer, trainer.current_epoch)
            if line:
                log.info(line + ("  (converged)" if bool(getattr(pl_module, "converged", False))
                                 else ""))
