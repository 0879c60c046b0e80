"""Output paths, checked before any work starts: run folders, evaluation folders, video files.

A mistyped or unwritable ``--out`` or ``--video`` must not cost a training run or a drive: each
harness asks here first, and gets a :class:`envs.config.ConfigError` naming the option and the
path (the CLI prints it as one line). Writability is tried, not guessed from permission bits:
``root`` passes every ``os.access`` test, yet cannot create a folder in ``/proc`` or ``/sys``
or on a read-only disk, so a probe folder (or file) is made and removed where the output will go.
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
from pathlib import Path

from envs.config import ConfigError

VIDEO_WRITERS = {".gif": ("imageio",), ".mp4": ("imageio", "imageio_ffmpeg")}
"""The packages each video format needs (both are dependencies of the project)."""


def _as_path(path: str | os.PathLike, option: str) -> Path:
    try:
        text = os.fspath(path)
    except TypeError:
        raise ConfigError(f"{option}: must be a path (str or pathlib.Path), got {path!r}") from None
    if not text:
        raise ConfigError(f"{option}: must be a non-empty path")
    return Path(text)


def _probe(folder: Path, option: str, target: Path, file: bool = False) -> None:
    """Make and remove a probe entry in ``folder``: ConfigError naming ``option`` when that fails."""
    try:
        if file:
            with tempfile.NamedTemporaryFile(dir=folder, prefix=".highway-loop-probe-"):
                pass
        else:
            os.rmdir(tempfile.mkdtemp(dir=folder, prefix=".highway-loop-probe-"))
    except OSError as err:
        raise ConfigError(f"{option}: cannot create {str(target)!r}: {str(folder)!r} takes no new "
                          f"{'file' if file else 'folder'} ({err.strerror or err})") from None


def check_folder(path: str | os.PathLike, option: str = "--out") -> Path:
    """``path`` as a folder that outputs can be written into: an existing folder, or one that can
    be created (its nearest existing parent is a folder we may write in). Creates nothing."""
    out = _as_path(path, option)
    if out.exists():
        if not out.is_dir():
            raise ConfigError(f"{option}: {str(out)!r} exists and is not a folder; name a folder")
        _probe(out, option, out)
        return out
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{option}: cannot create the folder {str(out)!r}: {str(parent)!r} is a file")
    _probe(parent, option, out)
    return out


def check_video(path: str | os.PathLike, option: str = "--video") -> Path:
    """``path`` as a video file to write: ``.gif`` or ``.mp4``, its writer packages importable, its
    folder existing and writable, and the path itself not a folder. Creates nothing."""
    out = _as_path(path, option)
    suffix = out.suffix.lower()
    if suffix not in VIDEO_WRITERS:
        raise ConfigError(f"{option}: the file must end in {' or '.join(VIDEO_WRITERS)}, got {str(out)!r}")
    missing = [name for name in VIDEO_WRITERS[suffix] if importlib.util.find_spec(name) is None]
    if missing:
        pip = " ".join(name.replace("_", "-") for name in missing)
        raise ConfigError(f"{option}: writing {suffix} needs {', '.join(missing)}, which is not installed "
                          f"(pip install {pip})")
    if out.is_dir():
        raise ConfigError(f"{option}: {str(out)!r} is a folder; name a file")
    folder = out.absolute().parent
    if not folder.is_dir():
        raise ConfigError(f"{option}: the folder of {str(out)!r} does not exist: {str(folder)!r}")
    _probe(folder, option, out, file=True)
    return out


__all__ = ["check_folder", "check_video", "VIDEO_WRITERS"]
