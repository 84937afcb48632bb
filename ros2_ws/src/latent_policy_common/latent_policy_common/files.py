"""Atomic, never-silently-overwriting file helpers (docs/design.md "Artifacts").

``write_in_folder`` is the write of a file whose folder a request named: the folder is opened
one component at a time from '/' with O_NOFOLLOW at the moment of writing (a component that is,
or was swapped into, a symbolic link is refused, never followed), and the file is written
atomically through that folder's descriptor, so a folder checked when a goal arrived cannot be
redirected by the time its result is written (time-of-check to time-of-use).
"""
from __future__ import annotations

import errno
from importlib import metadata
import json
import os
from pathlib import Path
import tempfile
from typing import Any, Callable

import numpy as np


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], mode: str = 'wb') -> Path:
    """Write a file through ``write(fileobj)`` into a temp file beside it, then rename.

    A process that dies mid-write leaves the previous version (or nothing), never half a file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


class UnsafeFolderError(ValueError):
    """A folder to write into that is, or has become, a symbolic link or no folder."""


_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC


def open_folder_nofollow(folder: str | os.PathLike, create: bool = False) -> int:
    """A descriptor of the absolute folder ``folder``, opened one component at a time from '/'
    without following any symbolic link; ``create`` makes missing components.

    Raises UnsafeFolderError naming the component that is a symbolic link or not a folder,
    FileNotFoundError for a missing one (without ``create``), OSError otherwise.
    """
    folder = Path(folder)
    if not folder.is_absolute():
        raise ValueError(f'{folder} is not an absolute path')
    fd = os.open('/', _DIR_FLAGS)
    try:
        walked = Path('/')
        for name in folder.parts[1:]:
            walked = walked / name
            try:
                try:
                    nfd = os.open(name, _DIR_FLAGS, dir_fd=fd)
                except FileNotFoundError:
                    if not create:
                        raise
                    try:
                        os.mkdir(name, 0o777, dir_fd=fd)
                    except FileExistsError:
                        pass  # made meanwhile: opened (and checked) below
                    nfd = os.open(name, _DIR_FLAGS, dir_fd=fd)
            except OSError as e:
                if e.errno in (errno.ELOOP, errno.ENOTDIR):
                    raise UnsafeFolderError(
                        f'{walked} is a symbolic link or not a folder (it was neither when '
                        'the request was checked?): refused, nothing written') from None
                raise
            os.close(fd)
            fd = nfd
    except BaseException:
        os.close(fd)
        raise
    return fd


def probe_writable(folder: str | os.PathLike) -> None:
    """OSError unless a file can really be created in the existing absolute ``folder``
    (a temporary file made and removed; os.access says yes to root on /proc)."""
    fd = open_folder_nofollow(folder)
    try:
        name = f'.write-probe.{os.getpid()}.{os.urandom(6).hex()}'
        os.close(os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600,
                         dir_fd=fd))
        os.unlink(name, dir_fd=fd)
    finally:
        os.close(fd)


def write_in_folder(folder: str | os.PathLike, name: str, data: bytes,
                    overwrite: bool = False) -> Path:
    """Write ``data`` as ``folder/name`` atomically, the folder (absolute, made if missing)
    opened without following symbolic links at this moment (see the module docstring).

    Without ``overwrite`` an existing file is never replaced (FileExistsError), checked by the
    atomic link of the finished temporary file; UnsafeFolderError when a component of the
    folder is a symbolic link or not a folder.
    """
    if not name or Path(name).name != name or name in ('.', '..'):
        raise ValueError(f'{name!r} is not a file name')
    fd = open_folder_nofollow(folder, create=True)
    try:
        tmp = f'.{name}.{os.urandom(6).hex()}.tmp'
        out = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC,
                      0o644, dir_fd=fd)
        try:
            with os.fdopen(out, 'wb') as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            if overwrite:
                os.replace(tmp, name, src_dir_fd=fd, dst_dir_fd=fd)
            else:
                os.link(tmp, name, src_dir_fd=fd, dst_dir_fd=fd, follow_symlinks=False)
                os.unlink(tmp, dir_fd=fd)
        except BaseException:
            try:
                os.unlink(tmp, dir_fd=fd)
            except FileNotFoundError:
                pass
            raise
        os.fsync(fd)
    finally:
        os.close(fd)
    return Path(folder) / name


def json_bytes(obj: Any) -> bytes:
    """``obj`` as the indented JSON ``write_json`` writes."""
    return json.dumps(obj, indent=2, sort_keys=True, default=_json_default).encode()


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON."""
    return atomic_write(path, lambda f: json.dump(obj, f, indent=2, sort_keys=True,
                                                  default=_json_default), mode='w')


def read_json(path: str | os.PathLike) -> Any:
    with open(path) as f:
        return json.load(f)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f'not JSON serialisable: {type(o).__name__}')


def package_versions(*names: str) -> dict[str, str]:
    """Versions of the named distributions (for specs and manifests)."""
    out = {}
    for n in names:
        try:
            out[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            out[n] = 'not installed'
    return out
