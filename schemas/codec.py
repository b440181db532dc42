"""Encoding and validated decoding of bus messages."""

from __future__ import annotations

from functools import cache
from typing import Any, TypeVar

import msgspec

from beltgrip.schemas.messages import Message

M = TypeVar("M", bound=Message)


def _enc_hook(obj: Any) -> Any:
    """numpy scalars (what numerical code naturally hands over) encode as plain numbers."""
    item = getattr(obj, "item", None)
    if item is not None and getattr(obj, "shape", None) == ():
        return item()
    raise NotImplementedError(f"cannot encode objects of type {type(obj).__name__}")


_encoder = msgspec.msgpack.Encoder(enc_hook=_enc_hook)


class MessageError(ValueError):
    """Bytes that are not a valid message of the expected type.

    The one error type every decoder raises: it names the topic (or type) and what was
    wrong, and no half-built message ever escapes.
    """

    def __init__(self, where: str, detail: str) -> None:
        super().__init__(f"{where}: {detail}")
        self.where = where
        self.detail = detail


def encode(msg: Message) -> bytes:
    """Plain MessagePack (a map keyed by field name)."""
    return _encoder.encode(msg)


@cache
def _decoder(cls: type[M]) -> msgspec.msgpack.Decoder:
    return msgspec.msgpack.Decoder(cls)


def decode(cls: type[M], data: bytes | bytearray | memoryview, where: str = "") -> M:
    """Decode and validate `data` as a `cls`, or raise MessageError naming `where`."""
    try:
        return _decoder(cls).decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise MessageError(where or cls.schema_name(), str(exc)) from None
    except Exception as exc:  # msgspec surfaces a few odd inputs as other errors
        raise MessageError(where or cls.schema_name(), f"{type(exc).__name__}: {exc}") from None


def json_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON Schema of a message type (MCAP schema encoding `jsonschema`)."""
    return msgspec.json.schema(cls)


def to_builtins(msg: Message) -> Any:
    """Plain dicts/lists (for JSON export and summaries)."""
    return msgspec.to_builtins(msg, enc_hook=_enc_hook)
