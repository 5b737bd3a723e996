"""When and how the control daemon writes its RBF weights into a :class:`CheckpointStore`.

* :class:`CheckpointWriter` saves generations in a worker thread, so fsync never stalls the
  control loop (the final one, at stop, is saved in the calling thread);
* :class:`CheckpointKeeper` decides: a generation is due every ``interval_s`` (0: only at
  stop), written only when the controller's health passes
  :func:`~firmware_py.persistence.health.judge` and the weights are finite; at start it
  finds the newest valid generation for the warm start.

Both log under the logger they are given (the daemon's), as the daemon did itself.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from firmware_py.persistence.checkpoint_store import CheckpointStore
from firmware_py.persistence.health import Health, HealthPolicy, judge
from firmware_py.persistence.weights_file import NetworkShape, RbfWeights

__all__ = ["CheckpointKeeper", "CheckpointWriter"]

_LOG = logging.getLogger("rbfbot.checkpoint")


class CheckpointWriter:
    """Saves weight generations in a worker thread, so fsync never stalls the loop.

    ``submit`` hands one snapshot over (one save runs and one more may wait; a snapshot
    beyond that is skipped and counted);
    ``save_now`` waits for the worker and saves in the calling thread.
    """

    def __init__(self, store: CheckpointStore, threaded: bool,
                 log: logging.Logger = _LOG) -> None:
        self.store = store
        self.threaded = threaded
        self.written = 0
        self.errors = 0
        self.skipped = 0
        self.last_path: Path | None = None
        self.last_error = ""
        self._log = log
        self._q: queue.Queue[RbfWeights | None] = queue.Queue(maxsize=1)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def _save(self, w: RbfWeights) -> Path | None:
        with self._lock:
            try:
                path = self.store.save(w)
            except Exception as exc:  # OSError, WeightsError, or a bug: the worker survives
                self.errors += 1
                self.last_error = str(exc)
                self._log.error("checkpoint failed: %s", exc)
                return None
            self.written += 1
            self.last_path = path
            self._log.info("checkpoint %s (update_count=%d)", path.name, w.update_count)
            return path

    def _work(self) -> None:
        while True:
            w = self._q.get()
            try:
                if w is None:
                    return
                self._save(w)
            finally:
                self._q.task_done()

    def submit(self, w: RbfWeights) -> bool:
        if not self.threaded:
            return self._save(w) is not None
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name="rbfbot-checkpoint",
                                            daemon=True)
            self._thread.start()
        try:
            self._q.put_nowait(w)
        except queue.Full:
            self.skipped += 1
            return False
        return True

    def save_now(self, w: RbfWeights) -> Path | None:
        self.drain()
        return self._save(w)

    def drain(self) -> None:
        if self._thread is not None:
            self._q.join()

    def close(self) -> None:
        if self._thread is not None:
            self._q.join()
            self._q.put(None)
            self._thread.join(timeout=10.0)
            self._thread = None


class CheckpointKeeper:
    """The daemon's checkpoints of its RBF weights: which generation warm-starts it, when
    one is due, whether one is worth keeping, and the writer that saves it.

    Args:
        store: the generations' folder.
        policy: what a generation must show to be written and to be loaded.
        interval_s: a periodic checkpoint is due this long after the previous one
            (taken, refused, or the loop's start), s; 0: only at stop.
        clock: the daemon's time source, s.
        threaded: periodic checkpoints are saved in a worker thread.
        log: where the checkpoints are logged.
    """

    def __init__(self, store: CheckpointStore, policy: HealthPolicy, interval_s: float,
                 clock: Callable[[], float], *, threaded: bool,
                 log: logging.Logger = _LOG) -> None:
        self.store = store
        self.policy = policy
        self.interval_s = interval_s
        self.writer = CheckpointWriter(store, threaded, log)
        self._now = clock
        self._log = log
        #: When the latest checkpoint was taken or refused, or the loop armed, s.
        self.last_t = math.nan
        #: Checkpoints not written because the weights were not worth keeping.
        self.refused = 0
        #: The generation the daemon warm-started from (its file name), if any.
        self.warm_start_from: str | None = None

    @property
    def written(self) -> int:
        return self.writer.written

    @property
    def last_path(self) -> Path | None:
        return self.writer.last_path

    def restart(self) -> None:
        """The next periodic checkpoint is due ``interval_s`` from now."""
        self.last_t = self._now()

    def load_newest(self, shape: NetworkShape,
                    initial_weight: float) -> tuple[RbfWeights, Path] | None:
        """The newest valid generation for ``shape`` (rejected ones logged), and its name
        remembered in :attr:`warm_start_from`; None (logged) = a cold start from
        ``initial_weight``."""
        folder = self.store.folder
        try:
            found = self.store.load_newest(shape, self.policy)
        except OSError as exc:
            self._log.warning("cold start: cannot read checkpoints in %s: %s", folder, exc)
            return None
        for rej in self.store.last_rejections:
            self._log.warning("checkpoint %s rejected (%s): %s", rej.path.name, rej.code,
                              rej.reason)
        if found is None:
            self._log.warning("cold start: no valid checkpoint in %s; the RBF weights start "
                              "at %g", folder, initial_weight)
            return None
        self.warm_start_from = found[1].name
        return found

    def worth_keeping(self, health: Health | None) -> bool:
        """Whether a generation taken in ``health`` may be written (it must say how healthy
        it is); a refusal is counted, logged and restarts the interval."""
        why = judge(health, replace(self.policy, require_record=True))
        if why is None:
            return True
        self.refused += 1
        self.last_t = self._now()
        self._log.warning("checkpoint skipped, not worth keeping: %s", why)
        return False

    def save(self, w: RbfWeights, wait: bool = False) -> bool:
        """Save ``w`` unless its weights are not finite: through the writer's thread, or
        (``wait``) in this one after any pending save. False when it was not saved (or,
        threaded, not handed over)."""
        if not np.all(np.isfinite(w.weights)):
            self._log.error("checkpoint skipped: the weights are not finite")
            return False
        self.last_t = self._now()
        if wait:
            return self.writer.save_now(w) is not None
        return self.writer.submit(w)

    def close(self) -> None:
        """Wait for the pending save and stop the worker thread."""
        self.writer.close()
