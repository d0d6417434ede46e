"""The planner's stored maps (`services.planner.library`): uploads in chunks, parsed before
they are written, written atomically; a file that does not parse is listed with its error and
never served; the bus messages of teaching and maps refuse malformed fields."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from services.common import ServiceError
from services.planner.library import MapLibrary
from shared.bus.codec import FieldError, decode, encode
from shared.bus.map_schemas import MapChunk, StoredMap, TeachRequest
from shared.bus.schemas import ErrorCode
from shared.method.topomap import load_map, map_to_bytes
from tests.support.scripted_system import LOOP_MAP


def _chunks(raw: bytes, n: int, name: str = "loop", upload: str = "u1") -> list[MapChunk]:
    size = -(-len(raw) // n)
    data = np.frombuffer(raw, np.uint8)
    return [MapChunk(upload_id=upload, name=name, index=k, total=n,
                     data=data[k * size:(k + 1) * size]) for k in range(n)]


def test_a_map_uploaded_in_chunks_is_stored_whole_and_listed(tmp_path: Path) -> None:
    lib = MapLibrary(tmp_path / "maps")
    raw = map_to_bytes(LOOP_MAP)
    *first, last = _chunks(raw, 3)
    for k, chunk in enumerate(reversed(first)):  # in any order
        reply = lib.receive(chunk)
        assert reply.received == k + 1 and reply.stored is None
        assert not (tmp_path / "maps" / "loop.snmap").exists()  # nothing before the last
    reply = lib.receive(last)
    assert reply.stored is not None and (reply.stored.n_nodes, reply.stored.n_edges) == (5, 5)
    assert sorted(p.name for p in (tmp_path / "maps").iterdir()) == ["loop.snmap"]
    assert load_map(tmp_path / "maps" / "loop.snmap").edges == LOOP_MAP.edges
    [entry] = lib.entries(active=None)
    assert (entry.name, entry.active, entry.n_nodes, entry.error) == ("loop", False, 5, None)
    lib.set_active("loop")
    assert lib.active_name() == "loop" and lib.entries("loop")[0].active


def test_a_broken_upload_or_file_is_refused_and_listed_never_served(tmp_path: Path) -> None:
    lib = MapLibrary(tmp_path / "maps")
    with pytest.raises(ServiceError) as e:
        lib.receive(_chunks(b"not a map at all", 1, name="bad")[0])
    assert e.value.code == ErrorCode.BAD_REQUEST and "not a stereonav map" in e.value.message
    assert not (tmp_path / "maps" / "bad.snmap").exists()
    raw = map_to_bytes(LOOP_MAP)
    first = _chunks(raw, 2)[0]
    lib.receive(first)
    with pytest.raises(ServiceError) as e:  # the same upload, another map's chunk
        lib.receive(_chunks(raw, 3, name="other")[1])
    assert e.value.code == ErrorCode.BAD_REQUEST
    (tmp_path / "maps").mkdir(exist_ok=True)
    (tmp_path / "maps" / "truncated.snmap").write_bytes(raw[: len(raw) // 2])
    [entry] = lib.entries(active=None)
    assert entry.name == "truncated" and "truncated or corrupt" in entry.error
    with pytest.raises(Exception, match="truncated or corrupt"):
        lib.load("truncated")
    with pytest.raises(ServiceError) as e:
        lib.load("absent")
    assert e.value.code == ErrorCode.NOT_FOUND


def test_a_planner_without_a_state_dir_keeps_no_maps() -> None:
    lib = MapLibrary(None)
    assert lib.entries(None) == [] and lib.active_name() is None
    with pytest.raises(ServiceError) as e:
        lib.receive(_chunks(map_to_bytes(LOOP_MAP), 1)[0])
    assert "no state directory" in e.value.message


def test_the_messages_refuse_malformed_fields() -> None:
    with pytest.raises(FieldError):
        TeachRequest(robot_id="r", name="../etc", n_nodes=4)  # a name is an id: no path
    with pytest.raises(FieldError):
        TeachRequest(robot_id="r", name="m", path_m=((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)))
    with pytest.raises(FieldError):
        TeachRequest(robot_id="r", name="m", n_nodes=1)
    with pytest.raises(FieldError):
        MapChunk(upload_id="u", name="m", index=2, total=2, data=np.zeros(3, np.uint8))
    msg = StoredMap(name="m", n_nodes=3, error="broken")
    assert decode(encode(msg), expected=StoredMap) == msg
