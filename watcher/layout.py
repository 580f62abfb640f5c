"""The hot folder's layout and which names in it are requests.

    DIR/incoming/    producers drop ``<id>.json`` here (write ``.<id>.json.tmp``, then rename)
    DIR/processing/  one claim folder per running job, ``<id>@<token>/``; empty when the daemon is idle
    DIR/done/        ``<id>/`` per finished job: request.json, the outputs, result.json (written last)
    DIR/failed/      ``<id>.json`` (the request, byte for byte) and ``<id>.error.json``

A job id is the request file's stem. Every path the daemon touches is built here from DIR plus a job id that
came from a directory listing of incoming/ (so it holds no separator), never from a field of a request.
"""
from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

REQUEST_SUFFIX = ".json"
#: Suffixes editors, downloaders and copy tools use while a file is still being written.
TEMP_SUFFIXES = (".tmp", ".temp", ".part", ".partial", ".crdownload", ".download", ".swp", ".swx", "~")
#: Longest job id kept as is; longer stems are shortened (and refused) so every derived name fits in 255 bytes.
MAX_ID_BYTES = 128


@dataclasses.dataclass(frozen=True)
class Layout:
    """The four folders of one hot folder (absolute paths)."""

    root: Path

    @property
    def incoming(self) -> Path:
        return self.root / "incoming"

    @property
    def processing(self) -> Path:
        return self.root / "processing"

    @property
    def done(self) -> Path:
        return self.root / "done"

    @property
    def failed(self) -> Path:
        return self.root / "failed"

    @classmethod
    def create(cls, root: Path | str) -> "Layout":
        """The layout of ``root``, creating any of the four folders that is missing."""
        layout = cls(Path(root).expanduser().resolve())
        for folder in (layout.incoming, layout.processing, layout.done, layout.failed):
            folder.mkdir(parents=True, exist_ok=True)
        return layout

    def done_dir(self, job_id: str) -> Path:
        return self.done / job_id

    def failed_request(self, job_id: str) -> Path:
        return self.failed / f"{job_id}{REQUEST_SUFFIX}"

    def failed_error(self, job_id: str) -> Path:
        return self.failed / f"{job_id}.error.json"


def is_private_name(name: str) -> bool:
    """True for a dotfile or a temporary name: a producer's own business while it writes, never a request."""
    return name.startswith(".") or any(name.endswith(s) for s in TEMP_SUFFIXES)


def is_request_name(name: str) -> bool:
    """True for ``<id>.json``; False for dotfiles, temporary names and anything else a producer may leave."""
    return name.endswith(REQUEST_SUFFIX) and name != REQUEST_SUFFIX and not is_private_name(name)


def job_id_of(name: str) -> str:
    """The job id of a request file name (its stem), shortened with a hash when too long to derive names from."""
    stem = name[: -len(REQUEST_SUFFIX)]
    if len(stem.encode("utf-8", "surrogateescape")) <= MAX_ID_BYTES:
        return stem
    digest = hashlib.sha256(stem.encode("utf-8", "surrogateescape")).hexdigest()[:12]
    return stem.encode("utf-8", "surrogateescape")[:96].decode("utf-8", "ignore") + "-" + digest


def id_is_shortened(name: str) -> bool:
    return job_id_of(name) != name[: -len(REQUEST_SUFFIX)]
