"""Is a folder on a network filesystem? inotify sees no writes made by other hosts there, so the daemon polls.

Read from /proc/mounts (Linux): the mount whose mount point is the longest prefix of the folder's real path.
"""
from __future__ import annotations

import os
from pathlib import Path

#: Filesystems whose files other machines write (inotify only reports this host's own changes on them).
NETWORK_FSTYPES = frozenset({
    "nfs", "nfs4", "cifs", "smb3", "smbfs", "ncpfs", "afs", "9p", "ceph", "glusterfs", "lustre", "gpfs",
    "beegfs", "orangefs", "ocfs2", "gfs2", "davfs", "fuse.sshfs", "fuse.glusterfs", "fuse.cephfs", "fuse.s3fs",
    "fuse.rclone", "fuse.gcsfuse", "fuse.juicefs", "fuse.davfs2", "fuse.goofys", "fuse.blobfuse",
})


def _unescape(field: str) -> str:
    # /proc/mounts writes space, tab, newline and backslash in paths as octal escapes (\040 ...).
    return field.replace("\\040", " ").replace("\\011", "\t").replace("\\012", "\n").replace("\\134", "\\")


def mount_of(path: Path, mounts_text: str | None = None) -> tuple[str, str] | None:
    """(mount point, fstype) of the mount holding ``path``, or None when /proc/mounts cannot be read."""
    if mounts_text is None:
        try:
            mounts_text = Path("/proc/mounts").read_text()
        except OSError:
            return None
    real = os.path.realpath(path)
    best: tuple[str, str] | None = None
    for line in mounts_text.splitlines():
        fields = line.split()
        if len(fields) < 3:
            continue
        point, fstype = _unescape(fields[1]), fields[2]
        inside = real == point or real.startswith(point.rstrip("/") + "/")
        if inside and (best is None or len(point) >= len(best[0])):
            best = (point, fstype)  # later lines win ties: they are mounted over the earlier ones
    return best


def network_fstype(path: Path, mounts_text: str | None = None) -> str | None:
    """The network filesystem type ``path`` lives on, or None for a local one (or when unknown)."""
    found = mount_of(path, mounts_text)
    if found is None:
        return None
    fstype = found[1]
    return fstype if fstype in NETWORK_FSTYPES or fstype.startswith(("nfs", "smb")) else None
