"""Ctrl-C that waits for the end of a training step, so that a checkpoint never holds half a step."""

from __future__ import annotations

import signal
import sys
import threading

__all__ = ["DeferInterrupt"]


class DeferInterrupt:
    """Hold a first Ctrl-C (SIGINT) until the ``with`` block ends, then raise ``KeyboardInterrupt``.

    A training step (forward with its BatchNorm updates, backward, optimiser step, counters, log entry) is thus
    never cut in half, and ``last.pt`` resumes exactly. A second Ctrl-C interrupts at once (a hung collective
    must still be stoppable). A ``RuntimeError`` inside the block after a first Ctrl-C becomes the
    ``KeyboardInterrupt`` too: under torchrun another rank stopped first and the step's collective failed, and the
    run stops as interrupted, not with a traceback. Outside the main thread, where Python cannot handle signals,
    this is a no-op.
    """

    def __enter__(self):
        self.pending, self.old = False, None
        if threading.current_thread() is threading.main_thread():
            # getsignal gives None for a handler not set from Python: put Python's default back then
            # (SIG_DFL is 0 and SIG_IGN 1, so test for None, not for truth)
            old = signal.getsignal(signal.SIGINT)
            self.old = signal.default_int_handler if old is None else old
            signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True
        print("\nstopping after this step (a second Ctrl-C stops at once, without saving it)", file=sys.stderr,
              flush=True)

    def __exit__(self, exc_type, exc, tb):
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        if self.pending and exc_type is None:
            raise KeyboardInterrupt
        if self.pending and exc_type is not None and issubclass(exc_type, RuntimeError):
            # the step failed after the Ctrl-C: under torchrun the signal reaches every rank, and a rank that was
            # between steps stops at once and leaves this step's collective ("Connection closed by peer")
            raise KeyboardInterrupt from exc
        return False
