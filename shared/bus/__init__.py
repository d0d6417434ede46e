"""The bus the stereonav services share: keys, wire messages, sessions, the worker pool.

- ``keys``: every Zenoh key expression, as constants or tiny functions that validate the ids
  they splice in (no wildcards can sneak in through a robot id).
- ``codec`` + ``schemas``: a message is a frozen dataclass with a type tag; on the wire it is a
  msgpack map ``{v, type, body}`` with numpy arrays as ``{dtype, shape, data}``. ``decode``
  checks size, version, type and every field, and raises ``WireError`` and nothing else, so a
  service answers bad input with an ``ErrorReply`` instead of crashing.
- ``session``: ``BusSettings`` (from ``STEREONAV_ZENOH_*``) and ``open_session``, the one
  way to open a Zenoh session; an embedded router and a free-port helper for the launcher and
  the tests.
- ``pool``: Zenoh has no queue groups, so the recognition pool is explicit: each worker
  declares a liveliness token and its own job queryable; ``WorkerPool`` (in the controller)
  follows the tokens, spreads jobs round-robin, runs a batch in parallel and re-sends a job
  only when its worker died or timed out.

Importing ``shared.bus`` loads keys, codec and schemas only (no Zenoh); import
``shared.bus.session`` and ``shared.bus.pool`` where a session is needed.
"""

from shared.bus import codec, keys, schemas  # noqa: F401  (schemas registers the messages)
from shared.bus.codec import MAX_PAYLOAD_BYTES, SCHEMA_VERSION, WireError, decode, encode

__all__ = [
    "MAX_PAYLOAD_BYTES",
    "SCHEMA_VERSION",
    "WireError",
    "codec",
    "decode",
    "encode",
    "keys",
    "schemas",
]
