"""The errors of the wire: each an :class:`~dtem.core.errors.InputError`
whose ``reason`` a node counts in its status (hierarchy: :mod:`dtem.wire`)."""

from __future__ import annotations

from dtem.core.errors import InputError, InvalidRemoteError

__all__ = [
    "DecodeError",
    "InvalidLabelError",
    "MessageError",
    "PayloadTooLargeError",
    "SchemaVersionError",
    "UnknownReceptorError",
    "WireError",
    "WrongTypeError",
]


class WireError(InputError):
    """The payload is not a valid message of this schema."""

    reason = "invalid_message"


class PayloadTooLargeError(WireError):
    reason = "too_large"


class DecodeError(WireError):
    reason = "decode_error"


class SchemaVersionError(WireError):
    reason = "schema_version"


class WrongTypeError(WireError):
    reason = "wrong_type"


class MessageError(WireError):
    reason = "invalid_message"


class UnknownReceptorError(InvalidRemoteError):
    reason = "unknown_receptor"


class InvalidLabelError(InputError):
    """A landmark label that is empty, longer than :data:`MAX_LABEL_BYTES` in
    UTF-8, or holds control characters."""

    reason = "invalid_label"
