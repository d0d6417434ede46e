"""The planner's stored maps: ``<state dir>/maps/<name>.snmap``, and which one it serves.

Maps come in taught through the running system (the controller uploads them in chunks,
`MapChunk`); each is parsed before it is written, and written atomically (a temporary file
renamed into place), so a listed map file is never half written. A file that does not parse
all the same (edited, truncated on another host) is listed with its error and never served.
The map the planner serves is named in ``<state dir>/maps/ACTIVE`` (written atomically too);
a planner started without an explicit map file serves it.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from pathlib import Path

import numpy as np

from services.common import ServiceError
from shared.bus.map_schemas import MapChunk, MapChunkReply, StoredMap
from shared.bus.schemas import ErrorCode
from shared.method.topomap import (
    MapFormatError,
    TopologicalMap,
    load_map,
    map_from_bytes,
    write_atomic,
)

log = logging.getLogger(__name__)

SUFFIX = ".snmap"
ACTIVE_FILE = "ACTIVE"
#: an upload whose chunks stop coming is dropped after this long [s]
UPLOAD_TTL_S = 600.0
#: uploads in flight at once
UPLOADS_MAX = 4


class MapLibrary:
    """The maps under ``directory`` (None: the planner has no state directory, nothing is
    kept). Thread-safe."""

    def __init__(self, directory: Path | None) -> None:
        self.directory = directory
        self._lock = threading.Lock()
        self._uploads: dict[str, tuple[str, int, dict[int, bytes], float]] = {}
        self._summaries: dict[tuple[str, int, int], StoredMap] = {}

    def _dir(self) -> Path:
        if self.directory is None:
            raise ServiceError(ErrorCode.BAD_REQUEST, "the planner has no state directory: "
                               "it keeps no maps (set STEREONAV_STATE_DIR)")
        return self.directory

    def path(self, name: str) -> Path:
        return self._dir() / f"{name}{SUFFIX}"

    # listing ----------------------------------------------------------------------------------

    def active_name(self) -> str | None:
        if self.directory is None:
            return None
        try:
            name = (self.directory / ACTIVE_FILE).read_text().strip()
        except OSError:
            return None
        return name or None

    def entries(self, active: str | None) -> list[StoredMap]:
        """Every stored map, by name; a file that does not parse carries its error."""
        if self.directory is None or not self.directory.is_dir():
            return []
        out = []
        for f in sorted(self.directory.glob(f"*{SUFFIX}")):
            try:
                st = f.stat()
            except OSError:
                continue  # removed meanwhile
            out.append(self._entry(f, st.st_mtime_ns, st.st_size, f.stem == active))
        return out

    def _entry(self, f: Path, mtime_ns: int, size: int, active: bool) -> StoredMap:
        key = (f.stem, mtime_ns, size)
        cached = self._summaries.get(key)
        if cached is None:
            try:
                cached = self._summary(f.stem, load_map(f), size, mtime_ns)
            except MapFormatError as e:
                log.warning("stored map %s does not parse: %s", f, e)
                cached = StoredMap(name=f.stem, size_bytes=size, modified_at_s=mtime_ns / 1e9,
                                   error=str(e)[:2000])
            self._summaries[key] = cached
        return dataclasses.replace(cached, active=active)

    @staticmethod
    def _summary(name: str, tmap: TopologicalMap, size: int, mtime_ns: int) -> StoredMap:
        seed = tmap.meta.get("world_seed")
        return StoredMap(name=name, n_nodes=len(tmap.nodes), n_edges=len(tmap.edges),
                         world_seed=None if seed is None else int(seed),
                         profile=tmap.meta.get("profile"), size_bytes=size,
                         modified_at_s=mtime_ns / 1e9)

    # loading and storing ----------------------------------------------------------------------

    def load(self, name: str) -> TopologicalMap:
        """Raises ServiceError not_found, or MapFormatError for a file that does not parse."""
        path = self.path(name)
        if not path.is_file():
            raise ServiceError(ErrorCode.NOT_FOUND, f"no stored map {name!r}")
        return load_map(path)

    def set_active(self, name: str) -> None:
        write_atomic(self._dir() / ACTIVE_FILE, name.encode())

    def receive(self, chunk: MapChunk) -> MapChunkReply:
        """Take one chunk; the last one of an upload parses the whole map and stores it
        (bad_request, and nothing written, when it does not parse)."""
        self._dir()
        now = time.monotonic()
        with self._lock:
            for uid, (_, _, _, t0) in list(self._uploads.items()):
                if now - t0 > UPLOAD_TTL_S:
                    del self._uploads[uid]
            name, total, parts, t0 = self._uploads.get(
                chunk.upload_id, (chunk.name, chunk.total, {}, now))
            if (name, total) != (chunk.name, chunk.total):
                raise ServiceError(ErrorCode.BAD_REQUEST, f"upload {chunk.upload_id}: chunk "
                                   f"for map {chunk.name!r} of {chunk.total}, not {name!r} of "
                                   f"{total}")
            if chunk.upload_id not in self._uploads and len(self._uploads) >= UPLOADS_MAX:
                raise ServiceError(ErrorCode.CONFLICT, "too many map uploads in flight")
            parts[chunk.index] = np.asarray(chunk.data, np.uint8).tobytes()
            self._uploads[chunk.upload_id] = (name, total, parts, t0)
            if len(parts) < total:
                return MapChunkReply(upload_id=chunk.upload_id, received=len(parts))
            del self._uploads[chunk.upload_id]
        raw = b"".join(parts[k] for k in range(total))
        try:
            tmap = map_from_bytes(raw, f"uploaded map {name!r}")
        except MapFormatError as e:
            raise ServiceError(ErrorCode.BAD_REQUEST, str(e)) from None
        path = self.path(name)
        write_atomic(path, raw)
        st = path.stat()
        log.info("stored map %s: %d nodes, %d edges, %d bytes", name, len(tmap.nodes),
                 len(tmap.edges), len(raw))
        return MapChunkReply(upload_id=chunk.upload_id, received=total,
                             stored=self._summary(name, tmap, st.st_size, st.st_mtime_ns))
