"""Progress for runs without a bar (``progress=false``, as under ``dvc repro``): a status line
at most every few seconds, quiet enough for a log file, loud enough to show a long stage lives."""

from __future__ import annotations

import logging
import time


class StatusLine:
    """``status(msg, *args)`` logs at most once every ``every_s`` seconds (``force``: now)."""

    def __init__(self, logger: logging.Logger, every_s: float = 60.0):
        self.logger, self.every_s = logger, every_s
        self._last = time.monotonic()

    def __call__(self, msg: str, *args, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last >= self.every_s:
            self._last = now
            self.logger.info(msg, *args)


def one_handler_for_lightning() -> None:
    """Lightning's top package adds its own console handler (``INFO: ...``) on import while
    its subpackages also propagate to the root logger that Hydra configured: every line then
    prints twice. Keep the root's (Hydra's format, and its job log file)."""
    root = logging.getLogger()
    if root.handlers:
        logging.getLogger("lightning").handlers.clear()
