"""Safe reading and unpacking of .fmu / .ssp archives and of the paths they reference.

Every place in fjedr that opens an archive goes through this module, and it checks
the whole archive *before* any third-party tool (fmpy, libcosim, fmucontainer) sees
it:

* every member name is a relative path that stays inside the archive's folder: no
  absolute name (``/x``, ``C:x``, ``\\\\host``), no ``..`` leaving the root, no NUL,
  no symbolic-link member, no two members of the same name (zip-slip);
* at most :data:`~fjedr.core.limits.MAX_ARCHIVE_MEMBERS` members and
  :data:`~fjedr.core.limits.MAX_UNPACKED_BYTES` unpacked in total (zip bomb); the sizes
  are checked from the directory before unpacking and counted again while
  unpacking (a member longer than it claims fails its CRC check in ``zipfile``).

:func:`inside` applies the same rule to a path that a file references (an SSD
component source, a plant's URDF): relative, and resolved (symbolic links
followed) inside its base folder.
"""
from __future__ import annotations

import os
import shutil
import stat
import zipfile
from pathlib import Path, PurePosixPath

from .limits import MAX_ARCHIVE_MEMBERS, MAX_UNPACKED_BYTES, LimitError
from ..errors import ParamError

__all__ = ["ArchiveError", "relative_name", "inside", "check_archive", "read_member", "extract"]

_CHUNK = 1 << 20


class ArchiveError(ParamError):
    """An archive or a referenced path that is refused: names the file, the member and the rule."""


def relative_name(name: str, where: str, key: str = "member") -> PurePosixPath:
    """``name`` as a normalised relative POSIX path that cannot leave its folder.

    Backslashes count as separators (Windows tools write them).  Raises
    :class:`ArchiveError` for an empty, absolute, drive-qualified, NUL-containing
    or escaping (``..``) name.
    """
    if not isinstance(name, str) or not name or "\x00" in name:
        raise ArchiveError(where, key, name, "must be a non-empty path without NUL characters")
    text = name.replace("\\", "/")
    if text.startswith("/") or (len(text) > 1 and text[1] == ":"):
        raise ArchiveError(where, key, name, "must be a relative path (absolute paths are refused)")
    parts: list[str] = []
    for part in text.split("/"):
        if part in ("", "."):
            continue
        if part == "..":
            if not parts:
                raise ArchiveError(where, key, name, "must stay inside its folder ('..' leaves it)")
            parts.pop()
        else:
            parts.append(part)
    if not parts:
        raise ArchiveError(where, key, name, "must name a file inside its folder")
    return PurePosixPath(*parts)


def inside(base: str | Path, name: str, where: str, key: str) -> Path:
    """The file ``base/name``, refused unless ``name`` is relative and it resolves inside ``base``.

    Symbolic links are followed before the check, so a link pointing out of ``base``
    is refused as well.
    """
    rel = relative_name(name, where, key)
    root = Path(base).resolve()
    target = (root / Path(*rel.parts)).resolve()
    if target != root and root not in target.parents:
        raise ArchiveError(where, key, name, f"resolves to {target}, outside its folder {root}")
    return target


def _is_symlink(info: zipfile.ZipInfo) -> bool:
    return info.create_system == 3 and stat.S_ISLNK(info.external_attr >> 16)


def check_archive(path: str | Path) -> list[zipfile.ZipInfo]:
    """Check every member of the zip archive ``path``; return its members (directories included).

    Raises :class:`ArchiveError` (not a zip file, unsafe member names, symbolic links,
    duplicates) or :class:`~fjedr.core.limits.LimitError` (member count, unpacked size).
    """
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise ArchiveError(where, "<file>", where, "no such file" if not path.exists() else "is not a regular file")
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as exc:
        raise ArchiveError(where, "<file>", where, f"is not a readable zip archive ({exc})") from None
    if len(infos) > MAX_ARCHIVE_MEMBERS:
        raise LimitError(where, "members", len(infos),
                         f"exceeds the limit of {MAX_ARCHIVE_MEMBERS} (archive member count)")
    files: set[PurePosixPath] = set()
    dirs: set[PurePosixPath] = set()
    total = 0
    for info in infos:
        rel = relative_name(info.filename, where)
        if _is_symlink(info):
            raise ArchiveError(where, "member", info.filename, "is a symbolic link (refused)")
        if rel in files and not info.is_dir():
            raise ArchiveError(where, "member", info.filename, "appears twice in the archive")
        folders = set(rel.parents) | ({rel} if info.is_dir() else set())
        clash = (folders & files) or ({rel} & dirs if not info.is_dir() else set())
        if clash:
            raise ArchiveError(where, "member", info.filename, f"{next(iter(clash))} is both a file and a "
                               "folder in the archive")
        dirs |= folders
        if not info.is_dir():
            files.add(rel)
        total += info.file_size
        if total > MAX_UNPACKED_BYTES:
            raise LimitError(where, "unpacked size", total,
                             f"exceeds the limit of {MAX_UNPACKED_BYTES} bytes (zip bomb guard)")
    return infos


def read_member(path: str | Path, name: str, limit: int = MAX_UNPACKED_BYTES) -> bytes:
    """The bytes of member ``name`` of a checked archive (at most ``limit`` bytes).

    Raises ``KeyError`` if there is no such member.
    """
    infos = {i.filename: i for i in check_archive(path)}
    info = infos[name]
    if info.file_size > limit:
        raise LimitError(str(path), name, info.file_size, f"exceeds the limit of {limit} bytes for this member")
    with zipfile.ZipFile(path) as z, z.open(info) as fh:
        return _read_bounded(fh, limit, str(path), name)


def _read_bounded(fh, limit: int, where: str, name: str) -> bytes:
    data = fh.read(limit + 1)
    if len(data) > limit:
        raise LimitError(where, name, len(data), f"exceeds the limit of {limit} bytes for this member")
    return data


def extract(path: str | Path, dest: str | Path) -> Path:
    """Unpack the archive ``path`` into the folder ``dest`` (created) after :func:`check_archive`.

    Members are written one by one, each below ``dest``; the bytes written are
    counted against :data:`~fjedr.core.limits.MAX_UNPACKED_BYTES`.  Returns ``dest``.
    On any error the partly unpacked ``dest`` is removed (if this call created it).
    """
    infos = check_archive(path)
    dest = Path(dest)
    created = not dest.exists()
    dest.mkdir(parents=True, exist_ok=True)
    root = dest.resolve()
    written = 0
    try:
        with zipfile.ZipFile(path) as z:
            for info in infos:
                rel = relative_name(info.filename, str(path))
                target = root.joinpath(*rel.parts)
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                if target.parent.resolve() != target.parent or target.is_symlink():
                    raise ArchiveError(str(path), "member", info.filename, "would be written through a link")
                with z.open(info) as src, open(target, "wb") as out:
                    while chunk := src.read(_CHUNK):
                        written += len(chunk)
                        if written > MAX_UNPACKED_BYTES:
                            raise LimitError(str(path), "unpacked size", written,
                                             f"exceeds the limit of {MAX_UNPACKED_BYTES} bytes (zip bomb guard)")
                        out.write(chunk)
                mode = (info.external_attr >> 16) & 0o777
                if info.create_system == 3 and mode:
                    os.chmod(target, (mode | 0o600) & 0o755)
    except (zipfile.BadZipFile, EOFError) as exc:
        if created:
            shutil.rmtree(dest, ignore_errors=True)
        raise ArchiveError(str(path), "<file>", str(path), f"is a damaged zip archive ({exc})") from None
    except BaseException:
        if created:
            shutil.rmtree(dest, ignore_errors=True)
        raise
    return dest
