"""In-memory image of an HDF5 file, its digest, and atomic writing.

Restart and snapshot files are assembled as a :class:`Node` tree (attributes, datasets,
sub-groups) before anything touches the disk, and read back into the same tree before any
value reaches the running problem. That is what makes restores all-or-nothing: a file is
read and checked completely in memory, then applied.

Every value is normalised once (:func:`normalize`) to a numpy array, a ``str`` or ``None``,
so the SHA-256 digest computed over the tree at write time is reproduced bit for bit by the
tree read back from disk. Datasets carry HDF5's Fletcher-32 checksum filter as well, so a
corrupted chunk is detected by HDF5 itself while reading.

HDF5 link names cannot contain ``/`` (and ``.`` alone is reserved), while field names and
registry keys may; names are therefore percent-encoded (:func:`encode_name`).
"""

import hashlib
import os
import tempfile

import numpy as np

__all__ = ["Node", "normalize", "encode_name", "decode_name", "write_tree", "read_tree",
           "digest", "atomic_write", "write_stamped"]


def encode_name(name):
    """HDF5-safe link name: ``%`` -> ``%25``, ``/`` -> ``%2F``, a leading ``.`` -> ``%2E``."""
    s = str(name).replace("%", "%25").replace("/", "%2F")
    if s.startswith("."):
        s = "%2E" + s[1:]
    return s or "%00"


def decode_name(s):
    """Inverse of :func:`encode_name`."""
    if s == "%00":
        return ""
    if s.startswith("%2E"):
        s = "." + s[3:]
    return s.replace("%2F", "/").replace("%25", "%")


def normalize(value):
    """Canonical form of a stored value: ``None``, ``str``, or a numpy array.

    Python and numpy scalars become 0-d arrays (``bool`` -> ``bool_``, ``int`` -> ``int64``,
    ``float`` -> ``float64``), so that what is hashed before writing is exactly what is
    read back.
    """
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, bool):
        return np.asarray(value, dtype=np.bool_)
    if isinstance(value, int):
        return np.asarray(value, dtype=np.int64)
    if isinstance(value, float):
        return np.asarray(value, dtype=np.float64)
    arr = np.asarray(value)
    if arr.dtype.kind not in "biufc":
        raise TypeError(f"cannot store a value of dtype {arr.dtype} ({type(value).__name__})")
    return np.ascontiguousarray(arr)


def to_python(value):
    """A stored value in user form: 0-d arrays become Python scalars, arrays stay arrays."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.item()
    return value


class Node:
    """One HDF5 group: ``attrs`` (name -> value), ``data`` (name -> array), ``groups``."""

    __slots__ = ("attrs", "data", "groups")

    def __init__(self):
        self.attrs = {}
        self.data = {}
        self.groups = {}

    def group(self, name):
        """The child group ``name``, created if absent."""
        g = self.groups.get(name)
        if g is None:
            g = self.groups[name] = Node()
        return g

    def set(self, name, value):
        """Store ``value`` as a dataset (arrays of ndim >= 1) or an attribute (anything else)."""
        v = normalize(value)
        if isinstance(v, np.ndarray) and v.ndim >= 1:
            self.data[name] = v
        else:
            self.attrs[name] = v


def _feed(h, value):
    if value is None:
        h.update(b"N")
    elif isinstance(value, str):
        b = value.encode("utf-8")
        h.update(b"S%d:" % len(b))
        h.update(b)
    else:
        a = np.ascontiguousarray(value)
        h.update(f"A{a.dtype.str}{a.shape}:".encode())
        h.update(a.tobytes())


def digest(node, skip_root_attrs=("digest",)):
    """SHA-256 hex digest of a tree (names, attributes, dtypes, shapes and bytes)."""
    h = hashlib.sha256()

    def walk(n, path, root):
        h.update(f"G{path}\n".encode())
        for k in sorted(n.attrs):
            if root and k in skip_root_attrs:
                continue
            h.update(f"a{k}=".encode())
            _feed(h, n.attrs[k])
        for k in sorted(n.data):
            h.update(f"d{k}=".encode())
            _feed(h, n.data[k])
        for k in sorted(n.groups):
            walk(n.groups[k], f"{path}/{k}", False)

    walk(node, "", True)
    return h.hexdigest()


def write_tree(h5group, node):
    """Write ``node`` into an open h5py group (names are used as given: encode them first)."""
    import h5py

    for k, v in node.attrs.items():
        h5group.attrs[k] = h5py.Empty("f8") if v is None else v
    for k, v in node.data.items():
        h5group.create_dataset(k, data=v, fletcher32=True, chunks=True if v.size else None)
    for k, child in node.groups.items():
        write_tree(h5group.create_group(k), child)


def read_tree(h5group, path_errors):
    """Read an open h5py group into a :class:`Node`.

    ``path_errors(path, exc)`` is called (and must raise) when an object cannot be read.
    """
    import h5py

    node = Node()
    for k in h5group.attrs:
        try:
            v = h5group.attrs[k]
        except Exception as exc:  # h5py raises OSError/KeyError/TypeError on damage
            path_errors(f"{h5group.name} attribute {k!r}", exc)
        if isinstance(v, h5py.Empty):
            v = None
        elif isinstance(v, bytes):
            v = v.decode("utf-8")
        elif not isinstance(v, str):
            v = np.asarray(v)
        node.attrs[k] = v
    for k in h5group:
        try:
            obj = h5group[k]
        except Exception as exc:
            path_errors(f"{h5group.name.rstrip('/')}/{k}", exc)
        if isinstance(obj, h5py.Group):
            node.groups[k] = read_tree(obj, path_errors)
        else:
            try:
                node.data[k] = np.ascontiguousarray(obj[()])
            except Exception as exc:
                path_errors(obj.name, exc)
    return node


def _current_umask():
    """The process's umask, read from /proc where the system has it: setting and restoring
    it (the portable way, used elsewhere) opens a window in which another thread's new
    files get mode 0666."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _replace_atomically(path, fill_tmp):
    """``fill_tmp(tmp)`` writes the whole content into ``tmp``, a hidden temporary file
    beside ``path`` (mkstemp's, already created); then it is fsynced, given the mode any
    new file would have under the process's umask (mkstemp makes it 0600), renamed onto
    ``path`` and the rename made durable. The temporary file is removed if anything
    raises. ``os.replace`` is atomic on POSIX within one file system, hence the temporary
    file beside the target."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp",
                               dir=directory)
    os.close(fd)
    try:
        fill_tmp(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_current_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


def write_atomically(path, write):
    """Write any file atomically: ``write(fh)`` fills a hidden temporary file (binary, in
    the same directory), which replaces ``path`` only once complete (see
    :func:`_replace_atomically`). A reader finds the previous file or the complete new
    one; an interrupted write leaves only a hidden ``.*.tmp`` file, which a new run's
    ``--overwrite`` clears. Returns ``path``."""
    def fill(tmp):
        with open(tmp, "wb") as fh:
            write(fh)

    return _replace_atomically(path, fill)


def atomic_write(path, fill):
    """Write an HDF5 file atomically: temporary file in the same directory, fsync, rename.

    Parameters
    ----------
    path : str or os.PathLike
        Final file name; its directory must exist.
    fill : callable
        ``fill(h5file)`` writes the content into the open temporary file.

    Notes
    -----
    A reader never sees a half-written file: it finds the previous file or the complete
    new one (:func:`_replace_atomically`). The temporary file is removed if ``fill``
    raises.
    """
    import h5py

    def fill_h5(tmp):
        with h5py.File(tmp, "w") as f:
            fill(f)
            f.flush()

    return _replace_atomically(path, fill_h5)


def write_stamped(target, tree):
    """Stamp a restart ``tree`` (``created``, and the ``digest`` over everything else) and
    write it to ``target`` atomically, creating missing parent directories; returns
    ``target``.

    Raises
    ------
    RestartError
        The file could not be written.
    """
    import datetime

    from ..errors import RestartError

    tree.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat(
        timespec="seconds")
    tree.attrs["digest"] = digest(tree)
    parent = os.path.dirname(os.path.abspath(target))
    try:
        os.makedirs(parent, exist_ok=True)
        return atomic_write(target, lambda f: write_tree(f, tree))
    except OSError as exc:
        raise RestartError(f"could not write restart file {target!r}: {exc}") from exc
