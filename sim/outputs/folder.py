"""A run's output folder: locked while a run writes it, its files appearing together or not at all.

Each file is written under a temporary name and renamed into place when the run has finished, the summary
last: a folder with summary.json holds one whole run. Taking the folder removes the outputs of the run it
replaces, so nothing stale can pass for this run's. An interrupted run keeps its recording, closed and
readable, as run.interrupted.rrd, and writes no summary.
"""

import errno
import fcntl
import os
import shutil
from pathlib import Path

from sim.errors import BadInput, RunFailed

SUMMARY, RECORDING, FIGURE = "summary.json", "run.rrd", "plan.png"
INTERRUPTED_RECORDING = "run.interrupted.rrd"
# The ROS 2 bag is a folder (rosbag2's metadata.yaml beside its MCAP file), published whole as the files are.
ROSBAG, INTERRUPTED_ROSBAG = "rosbag", "rosbag.interrupted"
LOCK = ".diffbot.lock"
OUTPUTS = (SUMMARY, RECORDING, FIGURE, INTERRUPTED_RECORDING)
FOLDERS = (ROSBAG, INTERRUPTED_ROSBAG)


class OutputUnusable(BadInput):
    """The folder cannot be made or taken: bad input (exit 2), and nothing in it is touched."""


class OutputBusy(OutputUnusable):
    """Another run holds the folder (exit 2)."""


class OutputError(RunFailed):
    """The folder or a file in it cannot be written (the message names which, and why)."""


class FolderLock:
    """An exclusive lock on a folder, held through a lock file in it that names the holder's pid: a second holder is
    refused at once, naming the first. Runs and sweeps each take one (their own file) for as long as they write."""

    def __init__(self, folder: Path, name: str, what: str) -> None:
        self.path, self.what = folder / name, what
        self.fd: int | None = None

    def acquire(self) -> None:
        """Take the lock; OutputUnusable if the folder cannot be made, OutputBusy if another holds it."""
        folder = self.path.parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise OutputUnusable(
                f"--out {folder}: cannot create the output directory there ({error.strerror or error})"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            # A lock on a file its holder has just unlinked guards nothing: the name must still be this file.
            if os.fstat(fd).st_ino != os.stat(self.path).st_ino:
                raise BlockingIOError
        except (BlockingIOError, FileNotFoundError):
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise OutputBusy(f"--out {folder}: another {self.what} is writing it (pid {holder})") from None
        self.fd = fd
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self.fd is not None:
            # Unlink while holding the lock, so a holder waiting on the old file does not take a stale one.
            self.path.unlink(missing_ok=True)
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> "FolderLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


class OutputDir:
    """`with OutputDir(path) as out:` holds the folder's lock; out.temporary(name) to write, out.commit() to publish."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.lock = FolderLock(self.path, LOCK, "diffbot run")
        self.pending: dict[str, Path] = {}
        self.staging: list[Path] = []  # the folders' staging folders, removed when the folder is released

    def __enter__(self) -> "OutputDir":
        self.lock.acquire()
        try:
            self._remove(OUTPUTS)
            self._remove_folders(FOLDERS)
        except BaseException:
            self.lock.release()
            raise
        return self

    def temporary(self, name: str) -> Path:
        """Where to write `name` until commit; a leftover of a crashed run under that name is removed first."""
        path = self.path / f".{name}.partial"
        path.unlink(missing_ok=True)
        self.pending[name] = path
        return path

    def temporary_folder(self, name: str) -> Path:
        """Where a folder output `name` is written until commit: `name` itself (not made here, its writer makes it,
        and may name its files after it) in a hidden staging folder; a leftover of a crashed run is removed first."""
        staging = self.path / f".{name}.partial"
        self._remove_folders([staging.name])
        try:
            staging.mkdir()
        except OSError as error:
            raise OutputError(f"{staging}: cannot write ({error.strerror or error})") from None
        self.staging.append(staging)
        self.pending[name] = staging / name
        return staging / name

    def write(self, name: str, data: bytes) -> None:
        """Write a whole file's bytes under its temporary name."""
        try:
            self.temporary(name).write_bytes(data)
        except OSError as error:
            raise OutputError(f"{self.path / name}: cannot write ({error.strerror or error})") from None

    def commit(self, order: tuple[str, ...] = (FIGURE, RECORDING, ROSBAG, SUMMARY)) -> None:
        """Rename every pending file into place, the summary last."""
        for name in sorted(self.pending, key=lambda n: order.index(n) if n in order else -1):
            self._publish(name, name)

    def keep_interrupted(self, recording: bytes) -> None:
        """An interrupted run: its recording (closed) is kept under a name that says so; nothing else is."""
        self.write(INTERRUPTED_RECORDING, recording)
        self._publish(INTERRUPTED_RECORDING, INTERRUPTED_RECORDING)

    def keep_interrupted_folder(self, name: str, final: str) -> None:
        """An interrupted run's folder output (closed), kept under a name that says so."""
        if name in self.pending and self.pending[name].exists():
            self._publish(name, final)

    def _publish(self, name: str, final: str) -> None:
        target = self.path / final
        try:
            source = self.pending.pop(name)
            if target.is_dir() and not source.is_dir():
                raise OSError(errno.EISDIR, "a directory is in the way")
            os.replace(source, target)
        except OSError as error:
            raise OutputError(f"{target}: cannot write ({error.strerror or error})") from None

    def _remove(self, names) -> None:
        for name in names:
            target = self.path / name
            try:
                target.unlink(missing_ok=True)
            except IsADirectoryError:
                raise OutputError(f"{target}: a directory is in the way of the run's output") from None
            except OSError as error:
                raise OutputError(f"{target}: cannot remove the old run's file ({error.strerror or error})") from None

    def _remove_folders(self, names) -> None:
        for name in names:
            target = self.path / name
            try:
                if target.is_dir() and not target.is_symlink():
                    shutil.rmtree(target)
                else:
                    target.unlink(missing_ok=True)
            except OSError as error:
                raise OutputError(f"{target}: cannot remove the old run's output ({error.strerror or error})") from None

    def __exit__(self, *exc) -> None:
        for path in self.pending.values():
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        self.pending.clear()
        for staging in self.staging:
            shutil.rmtree(staging, ignore_errors=True)
        self.staging.clear()
        self.lock.release()
