"""Wire messages of the mesh: pydantic models, msgpack codec, JSON Schemas.

Every message is one msgpack map with a schema version ``v`` and a ``type``
tag (``"sample"``, ``"activity"``, ...). Numpy arrays travel as a map
``{"dtype": "<f4", "shape": [90], "data": <bin>}`` (C order, little-endian
dtype strings), so a publisher in any language can build them by hand; see
``schemas/README.md``. :func:`encode` and :func:`decode` are the only ways in
and out: :func:`decode` turns every malformed payload into an
:class:`~dtem.core.errors.InputError` subclass whose ``reason`` is what node
status counts.

Errors raised here::

    InputError
    ├── WireError                 the payload is not a message of this schema
    │   ├── PayloadTooLargeError  more bytes than the key accepts ("too_large")
    │   ├── DecodeError           not msgpack / not a map ("decode_error")
    │   ├── SchemaVersionError    ``v`` is not SCHEMA_VERSION ("schema_version")
    │   ├── WrongTypeError        a message type this key does not take ("wrong_type")
    │   └── MessageError          fields fail validation ("invalid_message")
    ├── InvalidSampleError        NaN / inf / non-1-D sample ("invalid_sample")
    ├── InvalidLabelError         an empty, too long or control-character landmark
    │                             label ("invalid_label"); also a ValueError
    └── InvalidRemoteError
        └── UnknownReceptorError  an activity list names an id >= its sender's
                                  receptor count ("unknown_receptor")
"""

from __future__ import annotations

from .codec import (
    RemoteList,
    SampleRow,
    decode,
    decode_input,
    decode_list,
    encode,
    pack,
    peek_seq,
    plain_list,
    plain_sample,
    remote_list,
)
from .errors import (
    DecodeError,
    InvalidLabelError,
    MessageError,
    PayloadTooLargeError,
    SchemaVersionError,
    UnknownReceptorError,
    WireError,
    WrongTypeError,
)
from .fields import MAX_LABEL_BYTES, check_label
from .json_schema import check_json_schemas, json_schemas, write_json_schemas
from .messages import (
    MAX_BATCH,
    MAX_PAYLOAD,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    ActivityList,
    Event,
    HypothesisEntry,
    Landmark,
    MapSummary,
    Message,
    Prediction,
    Progress,
    Sample,
    Samples,
    Snapshot,
    SnapshotHeader,
    Status,
    StoreStatus,
)

__all__ = [
    "MAX_BATCH",
    "MAX_LABEL_BYTES",
    "MAX_PAYLOAD",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "ActivityList",
    "DecodeError",
    "Event",
    "HypothesisEntry",
    "InvalidLabelError",
    "Landmark",
    "MapSummary",
    "Message",
    "MessageError",
    "PayloadTooLargeError",
    "Prediction",
    "Progress",
    "RemoteList",
    "Sample",
    "SampleRow",
    "Samples",
    "SchemaVersionError",
    "Snapshot",
    "SnapshotHeader",
    "Status",
    "StoreStatus",
    "UnknownReceptorError",
    "WireError",
    "WrongTypeError",
    "check_json_schemas",
    "check_label",
    "decode",
    "decode_input",
    "decode_list",
    "encode",
    "json_schemas",
    "pack",
    "peek_seq",
    "plain_list",
    "plain_sample",
    "remote_list",
    "write_json_schemas",
]
