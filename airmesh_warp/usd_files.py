"""The files of USD stages: output paths checked before a run, and stages written atomically (usd_writer.py)."""

from __future__ import annotations

import os
import re
import sys
import tempfile

from .errors import InputError

SUPPORTED_EXTENSIONS = (".usda", ".usdc", ".usd")


def extension_of(path: str) -> str:
    """The output path's extension, checked: ``.usda``, ``.usdc`` or ``.usd``."""
    ext = os.path.splitext(str(path))[1].lower()
    if ext not in SUPPORTED_EXTENSIONS:
        raise InputError(
            f"output path {str(path)!r} has extension {ext or '(none)'!r}; "
            f"expected one of {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    return ext


def check_writable(path) -> None:
    """Raise ``InputError`` unless a stage can be written at ``path``. Leaves nothing behind.

    The extension must be ``.usda``, ``.usdc`` or ``.usd``; ``path`` must not be a directory; its
    directory must exist and be writable, or not exist yet below a writable existing directory
    (``save`` creates it). Writability is probed by creating and removing a temporary file, which
    is reliable where ``os.access`` is not (root, read-only mounts).
    """
    path = os.fspath(path)
    extension_of(path)
    full = os.path.abspath(path)
    if os.path.isdir(full):
        raise InputError(f"output path {path!r} is a directory")
    parent = os.path.dirname(full)
    probe_dir = parent
    while not os.path.exists(probe_dir):
        up = os.path.dirname(probe_dir)
        if up == probe_dir:
            break
        probe_dir = up
    if not os.path.isdir(probe_dir):
        raise InputError(f"cannot write {path!r}: {probe_dir!r} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".airmesh-probe-", dir=probe_dir)
    except OSError as exc:
        raise InputError(f"cannot write {path!r}: directory {probe_dir!r} is not writable ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


_STALE = re.compile(r"\.tmp-(?:(\d+)-)?[A-Za-z0-9_]+$")


def remove_stale_temporaries(path) -> list[str]:
    """Removes the hidden temporaries (``.<stem>.tmp-<pid>-*<ext>``) that a writer of ``path`` killed in
    the middle of a save left beside it: those of a process that no longer runs (on this machine), and
    those of the older unnamed form. Returns the removed paths."""
    full = os.path.abspath(os.fspath(path))
    directory, base = os.path.split(full)
    ext = os.path.splitext(base)[1]
    prefix = f".{base[: len(base) - len(ext)]}.tmp-"
    removed = []
    try:
        names = os.listdir(directory)
    except OSError:
        return removed
    for name in names:
        if not (name.startswith(prefix) and name.endswith(ext)):
            continue
        m = _STALE.search(name[: len(name) - len(ext)] if ext else name)
        if m is None:
            continue
        pid = m.group(1)
        if pid is not None and _running(int(pid)):
            continue  # another writer of the same path, still at work
        try:
            os.unlink(os.path.join(directory, name))
            removed.append(os.path.join(directory, name))
        except OSError:
            pass
    return removed


def _running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return pid < 2**22  # exists but is not ours (or an impossible id: not running)
    return True


def _export(layer, tmp: str) -> bool:
    return layer.Export(tmp)


def export_quietly(layer, tmp: str, shown: str) -> None:
    """``layer.Export(tmp)``; InputError with one line when it fails. USD reports a failing write (a full
    disk) with thousands of diagnostic lines on stderr before it raises: those are held back and only
    passed on when the export succeeded."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        saved = None
    capture = None
    if saved is not None:
        try:
            capture = tempfile.TemporaryFile()
            os.dup2(capture.fileno(), 2)
        except OSError:
            capture = None
    failure = None
    try:
        try:
            if not _export(layer, tmp):
                failure = "USD's Export returned false"
        except Exception as exc:  # pxr.Tf.ErrorException, among others
            failure = str(exc).strip()
    finally:
        held = b""
        if saved is not None:
            os.dup2(saved, 2)
            os.close(saved)
        if capture is not None:
            try:
                capture.seek(0)
                held = capture.read(1 << 16)
            except OSError:
                pass
            capture.close()
    if failure is None:
        if held.strip():
            sys.stderr.write(held.decode("utf-8", "replace"))
        return
    reason = _first_reason(failure or held.decode("utf-8", "replace"))
    try:
        st = os.statvfs(os.path.dirname(os.path.abspath(tmp)))
        if st.f_bavail * st.f_frsize < (1 << 20):
            reason = "no space left on the device"
    except OSError:
        pass
    raise InputError(f"cannot write {shown!r}: {reason}")


def _first_reason(text: str) -> str:
    """One short line out of USD's multi-line error text."""
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("Traceback"):
            continue
        m = re.search(r" : '(.*)'$", line) or re.search(r" -- (.*)$", line)  # Tf's "Error in 'F' at line N in file X : 'why'"
        return (m.group(1) if m else line)[:200]
    return "USD could not write the file"




def save_layer(layer, path: str, before_replace=None) -> None:
    """Writes ``layer`` to ``path`` atomically: a temporary beside it (same extension, so USD picks the same
    file format), then ``os.replace``. A failing write (a full disk, a vanished directory) raises InputError
    and leaves neither the target nor a temporary; temporaries that a killed writer left are removed first.
    ``before_replace()`` runs after the temporary is complete and before it replaces the target."""
    ext = extension_of(path)
    full = os.path.abspath(path)
    directory = os.path.dirname(full)
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create directory {directory!r} for {path!r} ({exc.strerror})") from None
    base = os.path.basename(full)
    stem = base[: -len(ext)]
    remove_stale_temporaries(full)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{stem}.tmp-{os.getpid()}-", suffix=ext, dir=directory)
    except OSError as exc:
        raise InputError(f"cannot write {path!r} ({exc.strerror})") from None
    os.close(fd)
    try:
        export_quietly(layer, tmp, path)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a result is an ordinary file
        if before_replace is not None:
            before_replace()
        try:
            os.replace(tmp, full)
        except OSError as exc:
            raise InputError(f"cannot write {path!r} ({exc.strerror or exc})") from None
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
