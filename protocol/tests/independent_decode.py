"""Decodes the golden vectors with implementations that share no code with the `protocol` crate.

Run by `protocol/tests/golden_vectors_python.rs` in a venv it creates (spacepackets, cobs, crcmod
from PyPI). For every `<name>.bin` / `<name>.json` pair in the directory given as argument:

- COBS (framed vectors): `cobs.cobs.decode` of the bytes before the 0x00 delimiter;
- CCSDS primary header (CCSDS 133.0-B): `spacepackets.ccsds.SpacePacketHeader.unpack`, each field
  against the JSON, and the packet length against the header's data length;
- secondary header: protocol version (u8), time (u64 BE), anti-replay counter (u32 BE; both
  directions since version 4);
- CRC-16/CCITT-FALSE: `crcmod.predefined` over every byte before the trailer, and over the whole
  packet (residue 0);
- the tag: the first 16 bytes of HMAC-SHA-256 (Python's `hmac`) over every byte before the tag,
  under the test-only key 0x00..0x1f (telecommands) or the telemetry key derived from it
  (HMAC-SHA-256(key, "ROBUST telemetry key v1"));
- payload: the bytes between the headers and the tag/CRC equal `payload_hex`, and a postcard
  decoder written here, guided by the JSON value (which gives the values, not the types), must
  consume exactly those bytes: unsigned varints (LEB128), zig-zag varints, raw u8, f32 LE,
  bool, enum variants as a varint index (the first payload byte is `message_type`), lists with
  or without a varint length (sequences or fixed arrays), `null` as a 0x00 Option tag, any value
  optionally behind a 0x01 Option tag.

Prints one line per vector and `checked N vectors`; exits 1 naming the first vector and field that
disagree.
"""

import hashlib
import hmac
import json
import math
import pathlib
import struct
import sys

import cobs.cobs
import crcmod.predefined
from spacepackets.ccsds.spacepacket import SpacePacketHeader

TEST_KEY = bytes(range(32))
TELEMETRY_KEY_LABEL = b"ROBUST telemetry key v1"
TAG_LEN = 16
CRC_LEN = 2
PRIMARY_LEN = 6


class Mismatch(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Mismatch(what)


def varint(data, pos):
    """LEB128 unsigned varint at pos: (value, next pos) or None."""
    value, shift = 0, 0
    while pos < len(data) and shift < 70:
        b = data[pos]
        value |= (b & 0x7F) << shift
        pos += 1
        if b & 0x80 == 0:
            return value, pos
        shift += 7
    return None


def f32_matches(json_value, raw):
    """The JSON prints the shortest decimal that reads back to the same f32."""
    (v,) = struct.unpack("<f", raw)
    if math.isnan(v):
        return False
    return struct.pack("<f", float(json_value)) == raw


def decodings(value, data, pos):
    """Every position at which an encoding of `value` starting at `pos` may end."""
    if pos < len(data) and data[pos] == 1 and value is not None:
        yield from decodings_plain(value, data, pos + 1)  # Option::Some
    yield from decodings_plain(value, data, pos)


def decodings_plain(value, data, pos):
    if value is None:
        if pos < len(data) and data[pos] == 0:
            yield pos + 1
        return
    if isinstance(value, bool):
        if pos < len(data) and data[pos] == int(value):
            yield pos + 1
        return
    if isinstance(value, int):
        v = varint(data, pos)
        if v is not None and v[0] == value:
            yield v[1]  # unsigned LEB128
        if v is not None and v[0] != value and (v[0] >> 1) ^ -(v[0] & 1) == value:
            yield v[1]  # zig-zag (signed)
        if 128 <= value <= 255 and pos < len(data) and data[pos] == value:
            yield pos + 1  # a raw u8 (below 128 it is the same byte as the varint)
        return
    if isinstance(value, float):
        if pos + 4 <= len(data) and f32_matches(value, data[pos : pos + 4]):
            yield pos + 4
        return
    if isinstance(value, str):
        # A unit enum variant (a varint index: the JSON names it, the index is the Rust
        # declaration order, which this decoder does not know) or a string (length + UTF-8).
        v = varint(data, pos)
        if v is not None:
            yield v[1]
            raw = value.encode()
            if v[0] == len(raw) and data[v[1] : v[1] + len(raw)] == raw:
                yield v[1] + len(raw)
        return
    if isinstance(value, list):
        v = varint(data, pos)
        if v is not None and v[0] == len(value):
            yield from sequence(value, data, v[1])
        yield from sequence(value, data, pos)  # a fixed-size array: no length
        return
    if isinstance(value, dict):
        keys = list(value)
        if len(keys) == 1 and keys[0][:1].isupper():
            # An externally tagged enum variant with data.
            v = varint(data, pos)
            if v is not None:
                yield from decodings(value[keys[0]], data, v[1])
            return
        yield from sequence([value[k] for k in keys], data, pos)
        return
    raise Mismatch(f"unexpected JSON value {value!r}")


def sequence(values, data, pos):
    if not values:
        yield pos
        return
    for nxt in decodings(values[0], data, pos):
        yield from sequence(values[1:], data, nxt)


def check_vector(json_path):
    vec = json.loads(json_path.read_text())
    name = json_path.stem
    raw = (json_path.parent / vec["file"]).read_bytes()
    check(len(raw) == vec["file_len"], "file_len")
    if vec["framed"]:
        check(raw[-1:] == b"\x00" and b"\x00" not in raw[:-1], "COBS delimiter: one 0x00, at the end")
        packet = cobs.cobs.decode(raw[:-1])
    else:
        packet = raw
    check(len(packet) == vec["packet_len"], "packet_len")

    ph = vec["primary_header"]
    h = SpacePacketHeader.unpack(packet)
    check(h.ccsds_version == ph["version"], "primary.version")
    check(int(h.packet_type) == ph["packet_type"], "primary.packet_type")
    check(int(h.sec_header_flag) == ph["secondary_header_flag"], "primary.secondary_header_flag")
    check(h.apid == ph["apid"], "primary.apid")
    check(int(h.seq_flags) == ph["sequence_flags"], "primary.sequence_flags")
    check(h.seq_count == ph["sequence_count"], "primary.sequence_count")
    check(h.data_len == ph["data_length"], "primary.data_length")
    check(len(packet) == PRIMARY_LEN + h.data_len + 1, "packet length against data_length")
    telecommand = ph["packet_type"] == 1
    check(ph["packet_type_name"] == ("telecommand" if telecommand else "telemetry"), "packet_type_name")

    sh = vec["secondary_header"]
    pos = PRIMARY_LEN
    check(packet[pos] == sh["protocol_version"], "secondary.protocol_version")
    (time_us,) = struct.unpack(">Q", packet[pos + 1 : pos + 9])
    check(time_us == sh["time_us"], "secondary.time_us")
    pos += 9
    # Both directions carry an anti-replay counter since protocol version 4.
    (counter,) = struct.unpack(">I", packet[pos : pos + 4])
    check(counter == sh["counter"], "secondary.counter")
    pos += 4

    crc = crcmod.predefined.mkCrcFun("crc-ccitt-false")
    check(packet[-CRC_LEN:].hex() == vec["crc_hex"], "crc_hex")
    check(crc(packet[:-CRC_LEN]) == int.from_bytes(packet[-CRC_LEN:], "big"), "CRC over the packet")
    check(crc(packet) == 0, "CRC residue over the whole packet")

    end = len(packet) - CRC_LEN
    # Telecommands are tagged under the key itself, telemetry under the telemetry key derived
    # from it: HMAC-SHA-256(key, "ROBUST telemetry key v1"), all 32 bytes.
    key = TEST_KEY if telecommand else hmac.new(TEST_KEY, TELEMETRY_KEY_LABEL, hashlib.sha256).digest()
    tag = packet[end - TAG_LEN : end]
    check(tag.hex() == vec["auth_tag_hex"], "auth_tag_hex")
    mac = hmac.new(key, packet[: end - TAG_LEN], hashlib.sha256).digest()[:TAG_LEN]
    check(hmac.compare_digest(mac, tag), "HMAC-SHA-256 tag under the " + ("test key" if telecommand else "telemetry key"))
    end -= TAG_LEN
    payload = packet[pos:end]
    check(payload.hex() == vec["payload_hex"], "payload_hex")
    first = varint(payload, 0)
    check(first is not None and first[0] == vec["message_type"], "message_type (the variant index)")
    variant = vec["payload"] if isinstance(vec["payload"], str) else next(iter(vec["payload"]))
    check(variant == vec["message"], "message name")
    check(
        any(p == len(payload) for p in decodings(vec["payload"], payload, 0)),
        "postcard payload: no encoding of the JSON value consumes exactly the payload bytes",
    )
    print(f"{name}: {len(packet)} bytes, apid {h.apid}, {vec['message']}: agrees")


def main():
    sys.setrecursionlimit(20000)
    directory = pathlib.Path(sys.argv[1])
    jsons = sorted(p for p in directory.glob("*.json"))
    for p in jsons:
        try:
            check_vector(p)
        except Mismatch as e:
            print(f"{p.name}: disagrees on {e}")
            sys.exit(1)
    print(f"checked {len(jsons)} vectors")


if __name__ == "__main__":
    main()
