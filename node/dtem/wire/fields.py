"""Field types the messages share: numpy arrays as ``{dtype, shape, data}``
maps, landmark labels, stream times."""

from __future__ import annotations

import math
import unicodedata
from collections.abc import Mapping
from typing import Annotated, Any

import numpy as np
import numpy.typing as npt
from pydantic import AfterValidator, Field, PlainSerializer, PlainValidator, WithJsonSchema

from .errors import InvalidLabelError

__all__ = ["ALLOWED_DTYPES", "MAX_LABEL_BYTES", "Label", "NDArray", "Time", "check_label"]

ALLOWED_DTYPES = frozenset({"<f4", "<f8", "<i4", "<i8", "|u1", "<u2", "<i2", "|b1"})
"""The dtypes an array may have on the wire."""

MAX_LABEL_BYTES = 256
"""Longest landmark label, in bytes of UTF-8."""


def check_label(label: object) -> str:
    """``label`` if it is a valid landmark label, else raise :class:`InvalidLabelError`.

    A label is a non-blank string of at most :data:`MAX_LABEL_BYTES` bytes of
    UTF-8 without control characters (Unicode categories Cc, Zl, Zp: newlines,
    tabs, escapes), so it prints on one line everywhere it is shown.
    """
    if not isinstance(label, str):
        raise InvalidLabelError(f"a landmark label is a string, got {type(label).__name__}")
    if not label.strip():
        raise InvalidLabelError("empty landmark label")
    try:
        size = len(label.encode("utf-8"))
    except UnicodeEncodeError:
        raise InvalidLabelError(f"landmark label {label!r} is not valid Unicode") from None
    if size > MAX_LABEL_BYTES:
        raise InvalidLabelError(
            f"landmark label of {size} bytes (UTF-8); at most {MAX_LABEL_BYTES}"
        )
    for i, c in enumerate(label):
        if unicodedata.category(c) in ("Cc", "Zl", "Zp"):
            raise InvalidLabelError(
                f"landmark label {label!r} holds a control character (U+{ord(c):04X} "
                f"at position {i})"
            )
    return label


def _array_from_wire(value: object) -> npt.NDArray[Any]:
    if isinstance(value, np.ndarray):
        return value
    if not isinstance(value, Mapping):
        raise ValueError("an array is a map {dtype, shape, data}")
    dtype = value.get("dtype")
    shape = value.get("shape")
    data = value.get("data")
    if not isinstance(dtype, str) or dtype not in ALLOWED_DTYPES:
        raise ValueError(f"array dtype {dtype!r} not one of {sorted(ALLOWED_DTYPES)}")
    if (
        not isinstance(shape, list | tuple)
        or len(shape) > 4
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
    ):
        raise ValueError(f"array shape {shape!r} is not a list of at most 4 sizes")
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ValueError("array data must be msgpack bin")
    dt = np.dtype(dtype)
    count = math.prod(shape)
    if len(data) != count * dt.itemsize:
        raise ValueError(
            f"array data has {len(data)} bytes, shape {list(shape)} needs {count * dt.itemsize}"
        )
    return np.frombuffer(data, dtype=dt).reshape(tuple(shape))


def _array_to_wire(arr: npt.NDArray[Any]) -> dict[str, Any]:
    a = np.ascontiguousarray(arr)
    dt = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
    return {"dtype": dt.str, "shape": list(a.shape), "data": a.astype(dt, copy=False).tobytes()}


_ARRAY_JSON_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "Array",
    "description": "A numpy array: C-order bytes of `shape` elements of `dtype` "
    "(numpy dtype string, little-endian: <f4, <f8, <i4, <i8, |u1, <u2, <i2, |b1).",
    "properties": {
        "dtype": {"type": "string", "enum": sorted(ALLOWED_DTYPES)},
        "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}, "maxItems": 4},
        "data": {"type": "string", "format": "binary", "description": "msgpack bin"},
    },
    "required": ["dtype", "shape", "data"],
    "additionalProperties": False,
}

NDArray = Annotated[
    npt.NDArray[Any],
    PlainValidator(_array_from_wire),
    PlainSerializer(_array_to_wire, return_type=dict),
    WithJsonSchema(_ARRAY_JSON_SCHEMA),
]
"""A numpy array field: a numpy array in Python, ``{dtype, shape, data}`` on the wire."""

Label = Annotated[
    str,
    Field(
        description="a landmark label: non-blank, at most 256 bytes of UTF-8, "
        "no control characters",
        # checked (in bytes) by check_label, so every bad label is "invalid_label"
        json_schema_extra={"minLength": 1, "maxLength": MAX_LABEL_BYTES},
    ),
    AfterValidator(check_label),
]
Time = Annotated[float, Field(allow_inf_nan=False, description="seconds, the stream's clock")]
