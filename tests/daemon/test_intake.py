"""Size and encoding before work (tjd.daemon.intake), on real zenoh.ZBytes."""

from __future__ import annotations

import hashlib

import zenoh

from tjd.daemon.intake import DIGEST_MAX_BYTES, Refused, read_payload
from tjd.errors import ErrorCode


class CountingZBytes:
    """A ZBytes stand-in that counts copies (to_bytes) and knows its length."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.copies = 0

    def __len__(self) -> int:
        return self.size

    def to_bytes(self) -> bytes:
        self.copies += 1
        return b"z" * self.size


def test_within_the_cap_the_bytes_come_through() -> None:
    got = read_payload(
        zenoh.ZBytes(b'{"id":"a"}'), zenoh.Encoding.APPLICATION_JSON, 100, key="tjd/arm/task"
    )
    assert got == b'{"id":"a"}'
    assert (
        read_payload(zenoh.ZBytes(b"{}"), zenoh.Encoding.ZENOH_BYTES, 100, key="k") == b"{}"
    )  # not set
    assert (
        read_payload(
            zenoh.ZBytes(b"{}"),
            zenoh.Encoding.APPLICATION_JSON.with_schema("tjd.Task"),
            100,
            key="k",
        )
        == b"{}"
    )
    assert read_payload(None, None, 100, key="k") == b""


def test_over_the_cap_refused_on_its_length_with_digest_and_head() -> None:
    data = b"[" + b"1," * 600
    got = read_payload(
        zenoh.ZBytes(data), zenoh.Encoding.APPLICATION_JSON, 1000, key="tjd/arm/plan"
    )
    assert isinstance(got, Refused) and got.code is ErrorCode.TOO_LARGE
    assert got.size_bytes == len(data) and got.sha256 == hashlib.sha256(data).hexdigest()
    assert got.head == data[:256]
    assert got.error() == {
        "code": "too_large",
        "path": "",
        "message": f"payload of {len(data)} bytes on tjd/arm/plan "
        "exceeds planner.max_payload_bytes 1000",
    }


def test_a_payload_too_large_to_read_is_not_copied_at_all() -> None:
    z = CountingZBytes(DIGEST_MAX_BYTES + 1)
    got = read_payload(z, None, 1 << 20, key="k")
    assert isinstance(got, Refused) and got.code is ErrorCode.TOO_LARGE
    assert (
        z.copies == 0
        and got.sha256 is None
        and got.head == b""
        and got.size_bytes == DIGEST_MAX_BYTES + 1
    )


def test_an_encoding_other_than_json_is_invalid_json_naming_it() -> None:
    for enc in (
        zenoh.Encoding.TEXT_PLAIN,
        zenoh.Encoding("application/cbor"),
        zenoh.Encoding("application/json5"),
    ):
        got = read_payload(zenoh.ZBytes(b"{}"), enc, 100, key="tjd/arm/task")
        assert isinstance(got, Refused) and got.code is ErrorCode.INVALID_JSON, enc
        name = str(enc)
        assert (
            f"payload encoding {name!r} on tjd/arm/task is not JSON" in got.message
            and got.encoding == name
        )
