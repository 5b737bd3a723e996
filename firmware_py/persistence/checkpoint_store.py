"""Crash-safe store of RBF weight checkpoints: numbered generations in one folder.

Layout of ``folder``::

    weights-00000041.json        generations, newest = highest number
    weights-00000042.json
    rejected/weights-00000043.json.checksum.20250101T120000.123456Z
                                 files that failed to load, moved aside, never deleted
    archive/20250101T120500.000001Z/weights-00000042.json
                                 generations archived by reset(), never deleted

Rules:

* :meth:`CheckpointStore.save` writes generation ``max + 1`` atomically (through
  :func:`firmware_py.persistence.weights_file.save`), reads it back, then prunes. Generation numbers
  never repeat: the next number is above every generation in the folder, in ``rejected/``
  and in ``archive/``. Pruning deletes only intact generations older than the newest
  ``keep`` intact ones; a damaged older generation found while pruning is moved aside
  into ``rejected/`` instead.
* :meth:`CheckpointStore.load_newest` tries generations newest first. A file that does not
  parse, fails its checksum, cannot be read or does not fit the network is moved into
  ``rejected/`` under ``<name>.<reason code>.<UTC timestamp>[.<n>]`` (a free name is always
  chosen, nothing is overwritten), and the next one is tried.
* A crash during :func:`~firmware_py.persistence.weights_file.save` can leave a partial
  temporary file
  ``.weights-<generation>.json.<random>.tmp``. Loaders never read these; ``save`` and
  ``load_newest`` DELETE them (they are incomplete writes whose previous generation is still
  on disk, so at most the last save is lost). ``reset`` archives them with the generations.
* One process writes to a store at a time (the daemon). Run ``reset`` with it stopped.

A process killed at any instant leaves the newest completed generation loadable. The kill
test in ``tests/test_checkpoint_store.py`` checks this for SIGKILL; against power loss the
store relies on fsync of the file and of the folder.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from firmware_py.core.files import fsync_dir
from firmware_py.persistence import weights_file
from firmware_py.persistence.health import Health, HealthPolicy, judge
from firmware_py.persistence.weights_file import (
    NetworkShape,
    RbfWeights,
    WeightsCorrupt,
    WeightsError,
)

__all__ = [
    "ARCHIVE_DIR",
    "REJECTED_DIR",
    "CheckpointStore",
    "GenerationInfo",
    "Rejection",
    "generation_of",
    "inspect_file",
]

log = logging.getLogger("rbfbot.checkpoint")

REJECTED_DIR = "rejected"
ARCHIVE_DIR = "archive"

_GEN_RE = re.compile(r"^weights-(\d{8,})\.json$")
# Also matches moved-aside names such as "weights-00000007.json.checksum.<timestamp>".
_GEN_PREFIX_RE = re.compile(r"^weights-(\d{8,})\.json")


def _is_temp_name(name: str) -> bool:
    """Temporary files written by :func:`weights_file.save` for a generation file."""
    return name.startswith(".weights-") and name.endswith(".tmp")


def generation_of(name: str) -> int | None:
    """Generation number of a file name ``weights-<generation>.json``, else None."""
    match = _GEN_RE.match(name)
    return int(match.group(1)) if match else None


def _timestamp() -> str:
    return datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")


@dataclass(frozen=True)
class GenerationInfo:
    """What :meth:`CheckpointStore.list` / :meth:`CheckpointStore.verify` found in one file.

    ``valid`` is False when the file cannot be read, is corrupt, or (verify with an
    expected network only) does not fit; ``reason`` then says why and ``code`` gives the
    short reason (``checksum``, ``parse``, ``fingerprint``, ``unreadable``, ...). ``update_count``,
    ``saved_unix_s`` and ``weights`` are set whenever the file itself is intact.
    """

    generation: int
    path: Path
    size: int
    valid: bool
    reason: str | None
    update_count: int | None
    saved_unix_s: float | None
    code: str | None = None
    weights: RbfWeights | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class Rejection:
    """A generation file that was moved aside.

    Attributes:
        path: where the file was.
        moved_to: where it is now, or None when moving it failed (it then stays in place).
        code: short reason (``checksum``, ``parse``, ``shape``, ``fingerprint``, ...).
        reason: readable explanation.
    """

    path: Path
    moved_to: Path | None
    code: str
    reason: str


def inspect_file(path: Path, shape: NetworkShape | None = None,
                 health: HealthPolicy | None = None) -> GenerationInfo:
    """Check one weights file without moving it.

    Integrity is always checked; the fit (:func:`~firmware_py.persistence.weights_file.
    check_fits`) when ``shape`` is given. ``generation`` is -1 when the name is not
    ``weights-<generation>.json``.
    """
    path = Path(path)
    gen = generation_of(path.name)
    generation = -1 if gen is None else gen
    try:
        size = path.stat().st_size
        w = weights_file.load(path)
    except WeightsError as exc:
        return GenerationInfo(generation, path, size, False, exc.detail, None, None, code=exc.code)
    except OSError as exc:
        return GenerationInfo(
            generation, path, -1, False, f"cannot read: {exc}", None, None, code="unreadable"
        )
    reason: str | None = None
    code: str | None = None
    if shape is not None:
        try:
            weights_file.check_fits(w, shape, source=str(path))
        except WeightsError as exc:
            reason, code = exc.detail, exc.code
    if reason is None and health is not None:
        why = judge(Health.from_meta(w.meta), health)
        if why is not None:
            reason, code = f"not worth keeping: {why}", "unhealthy"
    return GenerationInfo(
        generation,
        path,
        size,
        reason is None,
        reason,
        w.update_count,
        w.saved_unix_s,
        code=code,
        weights=w,
    )


class CheckpointStore:
    """Generations of weight files ``weights-<generation:08d>.json`` in ``folder``.

    Args:
        folder: the store's folder; created on the first :meth:`save`.
        keep: number of intact generations kept by pruning (at least 1).

    Attributes:
        last_rejections: files moved aside by the most recent :meth:`load_newest` or
            :meth:`save`, for the caller to report. (They are also logged as warnings on
            the ``rbfbot.checkpoint`` logger.)
    """

    def __init__(self, folder: Path | str, keep: int = 5) -> None:
        if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
            raise ValueError(f"keep must be an int >= 1, got {keep!r}")
        self.folder = Path(folder)
        self.keep = keep
        self.last_rejections: list[Rejection] = []
        self._last_generation = 0

    # ------------------------------------------------------------------ paths

    @property
    def rejected_dir(self) -> Path:
        """Folder that receives moved-aside files."""
        return self.folder / REJECTED_DIR

    @property
    def archive_dir(self) -> Path:
        """Folder that receives the generations archived by :meth:`reset`."""
        return self.folder / ARCHIVE_DIR

    def path_for(self, generation: int) -> Path:
        """File name of a generation."""
        return self.folder / f"weights-{generation:08d}.json"

    def generations(self) -> list[tuple[int, Path]]:
        """``(generation, path)`` of the generation files in the folder, oldest first."""
        found: list[tuple[int, Path]] = []
        for entry in self._scan(self.folder):
            generation = generation_of(entry.name)
            if generation is not None and entry.is_file():
                found.append((generation, Path(entry.path)))
        found.sort()
        return found

    def temp_files(self) -> list[Path]:
        """Leftover temporary files of interrupted saves."""
        return sorted(
            Path(e.path) for e in self._scan(self.folder) if _is_temp_name(e.name) and e.is_file()
        )

    @staticmethod
    def _scan(folder: Path) -> Iterator[os.DirEntry[str]]:
        try:
            with os.scandir(folder) as it:
                yield from it
        except (FileNotFoundError, NotADirectoryError):
            return

    def _next_generation(self) -> int:
        highest = self._last_generation
        folders = [self.folder, self.rejected_dir]
        folders += [Path(e.path) for e in self._scan(self.archive_dir) if e.is_dir()]
        for folder in folders:
            for entry in self._scan(folder):
                match = _GEN_PREFIX_RE.match(entry.name)
                if match:
                    highest = max(highest, int(match.group(1)))
        return highest + 1

    # ------------------------------------------------------------------ writing

    def save(self, w: RbfWeights) -> Path:
        """Write ``w`` as the next generation and prune; return the new file's path.

        ``saved_unix_s`` is set to the current time in the written file. The file is read
        back and verified before pruning. Leftover ``*.tmp`` files of earlier interrupted
        saves are deleted.

        Raises:
            WeightsCorrupt: ``w`` holds non-finite values (nothing is written), or the file
                read back is damaged (it is then moved into ``rejected/``).
            OSError: the file could not be written.
        """
        self.last_rejections = []
        self.folder.mkdir(parents=True, exist_ok=True)
        self._remove_temp_files()
        generation = self._next_generation()
        path = self.path_for(generation)
        weights_file.save(path, w.stamped())
        self._last_generation = generation
        log.debug("saved generation %d to %s (update_count=%d)", generation, path, w.update_count)
        self._prune(path)
        return path

    def _prune(self, newest: Path) -> None:
        intact = 0
        for generation, path in reversed(self.generations()):
            try:
                weights_file.load(path)
            except WeightsCorrupt as exc:
                self._reject(path, exc.code, exc.detail)
                if path == newest:
                    raise WeightsCorrupt(
                        f"{path}: read-back after save failed: {exc.detail}",
                        source=str(path),
                        code=exc.code,
                    ) from exc
                continue
            except OSError as exc:
                log.warning("cannot read %s while pruning, leaving it: %s", path, exc)
                continue
            intact += 1
            if intact > self.keep:
                try:
                    path.unlink()
                except FileNotFoundError:
                    pass
                else:
                    log.debug("pruned generation %d (%s)", generation, path)
        fsync_dir(self.folder)

    def _remove_temp_files(self) -> None:
        for tmp in self.temp_files():
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
                log.info("removed partial write %s left by an interrupted save", tmp)

    # ------------------------------------------------------------------ moving aside

    def _reject(self, path: Path, code: str, reason: str) -> Rejection:
        try:
            moved_to: Path | None = self._move_aside(path, code)
        except OSError as exc:
            log.error("could not move rejected %s aside (%s); reason: %s", path, exc, reason)
            moved_to = None
        else:
            log.warning("rejected %s (%s), moved to %s: %s", path.name, code, moved_to, reason)
        rejection = Rejection(path=path, moved_to=moved_to, code=code, reason=reason)
        self.last_rejections.append(rejection)
        return rejection

    def _move_aside(self, path: Path, code: str) -> Path:
        """Move ``path`` into ``rejected/`` under a name that is not taken yet."""
        self.rejected_dir.mkdir(parents=True, exist_ok=True)
        stem = f"{path.name}.{code}.{_timestamp()}"
        for n in range(100_000):
            target = self.rejected_dir / (stem if n == 0 else f"{stem}.{n}")
            try:
                os.link(path, target)  # fails if target exists: never overwrites
            except FileExistsError:
                continue
            except OSError:
                # No hard links on this file system (e.g. FAT): check, then rename.
                if os.path.lexists(target):
                    continue
                os.rename(path, target)
            else:
                os.unlink(path)
            fsync_dir(self.rejected_dir)
            fsync_dir(path.parent)
            return target
        raise FileExistsError(f"no free name for {stem} in {self.rejected_dir}")

    # ------------------------------------------------------------------ reading

    def load_newest(self, shape: NetworkShape, health: HealthPolicy | None = None
                    ) -> tuple[RbfWeights, Path] | None:
        """Load the newest generation that is intact, fits the network ``shape`` and (given
        ``health``) was taken while the controller was healthy.

        Generations that are damaged, unreadable or do not fit are moved into
        ``rejected/`` (see :attr:`last_rejections`) and the next older one is tried.
        Leftover ``*.tmp`` files are deleted first.

        Returns:
            ``(weights, path)``, or None when no valid generation is left; the caller then
            starts cold.
        """
        self.last_rejections = []
        self._remove_temp_files()
        for _generation, path in reversed(self.generations()):
            try:
                w = weights_file.load(path)
                weights_file.check_fits(w, shape, source=str(path))
                why = judge(Health.from_meta(w.meta), health) if health is not None else None
                if why is not None:
                    self._reject(path, "unhealthy", f"not worth keeping: {why}")
                    continue
            except WeightsError as exc:
                self._reject(path, exc.code, exc.detail)
                continue
            except FileNotFoundError:
                continue  # vanished since the listing
            except OSError as exc:
                self._reject(path, "unreadable", f"cannot read: {exc}")
                continue
            log.info("loaded %s (update_count=%d)", path, w.update_count)
            return w, path
        log.info("no valid generation in %s", self.folder)
        return None

    def verify(self, shape: NetworkShape | None = None, health: HealthPolicy | None = None
               ) -> list[GenerationInfo]:
        """Check every generation, oldest first, without moving anything.

        Without ``shape`` only integrity is checked (parse, checksum, values); with it the
        fit as well; with ``health`` also the health the generation records.
        """
        return [inspect_file(path, shape, health) for _generation, path in self.generations()]

    # ------------------------------------------------------------------ reset

    def reset(self) -> Path | None:
        """Archive every generation (and leftover ``*.tmp`` file) so the next start is cold.

        Files are moved into a new ``archive/<UTC timestamp>/`` folder; nothing is deleted.
        ``rejected/`` is left as it is. Generation numbers continue after a reset.

        Returns:
            the archive folder, or None when there was nothing to archive.
        """
        files = [path for _generation, path in self.generations()] + self.temp_files()
        if not files:
            log.info("reset: nothing to archive in %s", self.folder)
            return None
        self._last_generation = max(self._last_generation, self._next_generation() - 1)
        self.archive_dir.mkdir(parents=True, exist_ok=True)
        stem = _timestamp()
        for n in range(100_000):
            dest = self.archive_dir / (stem if n == 0 else f"{stem}.{n}")
            try:
                dest.mkdir()
            except FileExistsError:
                continue
            break
        else:  # pragma: no cover - would need 100000 resets within a microsecond
            raise FileExistsError(f"no free archive name for {stem} in {self.archive_dir}")
        fsync_dir(self.archive_dir)
        for path in files:
            os.rename(path, dest / path.name)
        fsync_dir(dest)
        fsync_dir(self.folder)
        log.info("reset: archived %d file(s) from %s to %s", len(files), self.folder, dest)
        return dest

    # Defined last: inside the class body the name ``list`` means this method afterwards.
    def list(self) -> list[GenerationInfo]:
        """Every generation, oldest first, with its integrity (no fit check, nothing moved)."""
        return self.verify()
