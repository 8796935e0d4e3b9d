#!/usr/bin/env python3
"""Independent validator for quadsim's MCAP flight logs.

Usage:
    python3 tests/validate_mcap.py FILE [--allow-unfinished] [--expect-topic TOPIC:COUNT ...]
                                        [--max-errors N] [--foxglove-lint {warn,error,off}]

What it checks, using the PyPI `mcap` package (reader) and `jsonschema`:

* the file starts with the MCAP magic and a Header record;
* every channel has message_encoding "json" and a schema whose encoding is "jsonschema", or
  message_encoding "protobuf" and a schema whose encoding is "protobuf" (a serialized
  FileDescriptorSet that defines the schema's name);
* every schema is valid JSON Schema (the draft named by its "$schema", draft 2020-12 when absent,
  which is what Foxglove's own schemas rely on);
* every message is strict UTF-8 JSON (no NaN/Infinity tokens, no duplicate keys) whose root is an
  object, and validates against its channel's embedded schema (one compiled validator per schema
  id); a protobuf message decodes (PyPI `protobuf`, from the embedded descriptor set) and
  re-encodes to the same bytes (every byte a declared field, in the canonical form);
* chunk CRCs (when the writer set them) and the data-section CRC;
* a complete file (footer and closing magic present) must also be readable through its summary:
  mcap's seeking reader (`make_reader(...).iter_messages()`, the path that uses the chunk indexes,
  as Foxglove does) must see the same number of messages per channel, and the summary's
  statistics, when present, must agree;
* `--expect-topic TOPIC:COUNT` asserts exact message counts per topic.

A recorder killed with SIGKILL leaves a file without summary/footer, usually cut in the middle of
a chunk. Such a file is refused (exit 1) unless `--allow-unfinished` is given; then every complete
record before the cut (the flushed chunks) is read sequentially with mcap's StreamReader, the
incomplete tail is reported and ignored, and the file passes if everything read validates.

It also lints every embedded schema for what Foxglove's JSON Schema parser is known to accept
(single string "type" per property among boolean/string/number/integer/object/array, objects with
"properties", arrays with typed "items", enums as "oneOf" of numeric "const", no "$ref"), because
a schema Foxglove cannot parse makes its whole topic undecodable in the app. By default these are
warnings that do not change the exit status (`--foxglove-lint error` makes them failures).

Exit status: 0 when everything validates (and the expected counts match), 1 otherwise, 2 for a
command-line error.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import struct
import sys
from collections import OrderedDict
from typing import Any, Dict, List, Optional, Tuple

try:
    import jsonschema
    from jsonschema.validators import validator_for
    from mcap.exceptions import EndOfFile
    from mcap.reader import make_reader
    from mcap.records import Channel, Footer, Header, Message, Schema
    from mcap.stream_reader import CRCValidationError, StreamReader
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
except ImportError as exc:  # pragma: no cover - depends on the environment
    sys.stderr.write(
        f"validate_mcap.py: missing dependency ({exc}); "
        "install with: python3 -m pip install -r tests/requirements.txt\n"
    )
    sys.exit(2)

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_CHUNK = 0x06
OPCODE_NAMES = {
    0x01: "Header",
    0x02: "Footer",
    0x03: "Schema",
    0x04: "Channel",
    0x05: "Message",
    0x06: "Chunk",
    0x07: "MessageIndex",
    0x08: "ChunkIndex",
    0x09: "Attachment",
    0x0A: "AttachmentIndex",
    0x0B: "Statistics",
    0x0C: "Metadata",
    0x0D: "MetadataIndex",
    0x0E: "SummaryOffset",
    0x0F: "DataEnd",
}


# --------------------------------------------------------------------------------------------
# Framing scan: where does the last complete record end?


class Framing:
    """Result of walking the record framing (opcode u8, length u64, body) without parsing."""

    def __init__(self) -> None:
        self.file_size = 0
        self.complete = False  # footer record followed by the closing magic
        self.good_end = 0  # offset just past the last complete record
        self.records = 0
        self.chunks = 0
        self.has_header = False
        self.tail: Optional[str] = None  # description of the incomplete tail, if any


def scan_framing(path: str) -> Framing:
    fr = Framing()
    fr.file_size = os.path.getsize(path)
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise ValueError("not an MCAP file (bad or missing leading magic)")
        pos = len(MAGIC)
        fr.good_end = pos
        while True:
            head = f.read(9)
            if len(head) == 0:
                fr.tail = f"file ends at byte {pos} after a complete record, with no footer"
                return fr
            if len(head) < 9:
                fr.tail = (
                    f"record header cut at byte {pos} ({len(head)} of 9 bytes present)"
                )
                return fr
            opcode, length = struct.unpack("<BQ", head)
            name = OPCODE_NAMES.get(opcode, f"opcode 0x{opcode:02x}")
            if opcode == 0x00:
                fr.tail = f"invalid record (opcode 0x00) at byte {pos}: treated as unwritten tail"
                return fr
            body_start = pos + 9
            available = fr.file_size - body_start
            if length == _PLACEHOLDER:
                # streaming writers (mcap-rust) write a placeholder length while a chunk is open
                fr.tail = (
                    f"{name} record at byte {pos} was still being written (length not yet "
                    f"patched; {max(available, 0)} body bytes present)"
                )
                return fr
            if length > available:
                fr.tail = (
                    f"{name} record at byte {pos} cut: {max(available, 0)} of {length} body "
                    f"bytes present"
                )
                return fr
            if opcode == OP_HEADER and fr.records == 0:
                fr.has_header = True
            if opcode == OP_CHUNK:
                problem = _chunk_header_problem(f, length)
                if problem:
                    fr.tail = f"Chunk record at byte {pos} {problem}"
                    return fr
                fr.chunks += 1
            fr.records += 1
            pos = body_start + length
            fr.good_end = pos
            f.seek(pos)
            if opcode == OP_FOOTER:
                closing = f.read(len(MAGIC))
                if closing == MAGIC:
                    fr.complete = True
                    fr.good_end = pos + len(MAGIC)
                    if fr.good_end != fr.file_size:
                        fr.tail = (
                            f"{fr.file_size - fr.good_end} stray bytes after the closing magic"
                        )
                else:
                    fr.tail = "footer present but the closing magic is missing or cut"
                return fr


_PLACEHOLDER = 0xFFFF_FFFF_FFFF_FFFF


def _chunk_header_problem(f: Any, length: int) -> Optional[str]:
    """Reads a chunk's header (the file is positioned at its body). None when it is sane."""
    fixed = f.read(8 + 8 + 8 + 4 + 4)  # start, end, uncompressed_size, uncompressed_crc, len
    if len(fixed) < 32:
        return "has a truncated header"
    _start, _end, uncompressed_size, _crc, name_len = struct.unpack("<QQQII", fixed)
    if 32 + name_len + 8 > length:
        return "has an inconsistent header (compression name runs past the record)"
    f.seek(name_len, io.SEEK_CUR)
    (compressed_size,) = struct.unpack("<Q", f.read(8))
    if uncompressed_size == _PLACEHOLDER or compressed_size == _PLACEHOLDER:
        return "was still being written (header not yet patched)"
    if 32 + name_len + 8 + compressed_size > length:
        return "has an inconsistent header (compressed size runs past the record)"
    return None


class LimitedReader(io.RawIOBase):
    """A read-only view of the first `limit` bytes of a file."""

    def __init__(self, f: io.BufferedReader, limit: int) -> None:
        self._f = f
        self._left = limit

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        if self._left <= 0:
            return 0
        n = min(len(b), self._left)
        data = self._f.read(n)
        b[: len(data)] = data
        self._left -= len(data)
        return len(data)


# --------------------------------------------------------------------------------------------
# JSON handling


def _reject_constant(token: str) -> Any:
    raise ValueError(f"non-standard JSON token {token}")


def _no_duplicate_keys(pairs: List[Tuple[str, Any]]) -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate key {k!r}")
        out[k] = v
    return out


def strict_json(data: bytes) -> Any:
    text = data.decode("utf-8")  # strict: invalid UTF-8 raises
    return json.loads(
        text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicate_keys
    )


def json_path(path: Any) -> str:
    out = "$"
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else f".{p}"
    return out


# --------------------------------------------------------------------------------------------
# Foxglove compatibility lint (mirrors the documented/observed behaviour of Foxglove's JSON
# Schema parser: it turns each schema into message definitions and throws on anything else,
# which makes the whole channel undecodable in the app).

_FOX_SCALARS = {"boolean", "string", "number", "integer"}


def foxglove_lint(schema: Any) -> List[str]:
    problems: List[str] = []

    def has_ref(node: Any, path: str) -> None:
        if isinstance(node, dict):
            if "$ref" in node:
                problems.append(f"{path}: uses $ref (Foxglove does not support JSON references)")
            for k, v in node.items():
                has_ref(v, f"{path}.{k}")
        elif isinstance(node, list):
            for i, v in enumerate(node):
                has_ref(v, f"{path}[{i}]")

    def obj(node: Any, path: str) -> None:
        if not isinstance(node, dict) or node.get("type") != "object":
            problems.append(f'{path}: expected "type": "object"')
            return
        props = node.get("properties")
        if not isinstance(props, dict):
            problems.append(f'{path}: an object needs "properties" (may be {{}})')
            return
        for name, field in props.items():
            fpath = f"{path}.{name}"
            if not isinstance(field, dict):
                problems.append(f"{fpath}: property schema is not an object")
                continue
            if isinstance(field.get("oneOf"), list):
                if not all(
                    isinstance(a, dict)
                    and isinstance(a.get("const"), (int, float))
                    and not isinstance(a.get("const"), bool)
                    for a in field["oneOf"]
                ):
                    problems.append(f"{fpath}: oneOf alternatives must all be numeric const")
                continue
            t = field.get("type")
            if not isinstance(t, str):
                problems.append(
                    f"{fpath}: \"type\" must be a single string, got {json.dumps(t)}"
                )
            elif t == "string":
                if field.get("contentEncoding") not in (None, "base64"):
                    problems.append(f"{fpath}: unsupported contentEncoding")
            elif t in _FOX_SCALARS:
                pass
            elif t == "object":
                obj(field, fpath)
            elif t == "array":
                items = field.get("items")
                it = items.get("type") if isinstance(items, dict) else None
                if not isinstance(it, str) or it not in _FOX_SCALARS | {"object"}:
                    problems.append(
                        f"{fpath}: array items need a single type among boolean, string, "
                        f"number, integer, object; got {json.dumps(it)}"
                    )
                elif it == "string" and items.get("contentEncoding") is not None:
                    problems.append(f"{fpath}: contentEncoding not supported on array items")
                elif it == "object":
                    obj(items, f"{fpath}[]")
            else:
                problems.append(f"{fpath}: unsupported type {json.dumps(t)}")

    has_ref(schema, "$")
    obj(schema, "$")
    return problems


# --------------------------------------------------------------------------------------------
# Validation


class ProtobufCheck:
    """A protobuf message class from an embedded descriptor set."""

    def __init__(self, cls: Any) -> None:
        self.cls = cls

    def check(self, data: bytes) -> Optional[str]:
        try:
            msg = self.cls.FromString(data)
        except Exception as exc:  # the library's DecodeError and friends
            return f"not a {self.cls.DESCRIPTOR.full_name}: {exc}"
        msg.DiscardUnknownFields()
        if msg.SerializeToString() != data:
            return "does not re-encode to the same bytes (undeclared fields, or not canonical)"
        return None


class TopicStats:
    def __init__(self, topic: str, schema_name: str) -> None:
        self.topic = topic
        self.schema_name = schema_name
        self.count = 0
        self.invalid = 0


class Validator:
    def __init__(self, max_errors: int, lint_mode: str) -> None:
        self.max_errors = max_errors
        self.lint_mode = lint_mode
        self.errors: List[str] = []  # first few detailed errors
        self.error_count = 0
        self.warnings: List[str] = []
        self.schemas: Dict[int, Schema] = {}
        self.compiled: Dict[int, Any] = {}  # schema id -> compiled validator, or None if bad
        self.channels: Dict[int, Channel] = {}
        self.bad_channels: Dict[int, str] = {}
        self.topics: "OrderedDict[int, TopicStats]" = OrderedDict()
        self.messages = 0
        self.header: Optional[Header] = None
        self.footer: Optional[Footer] = None

    def fail(self, text: str) -> None:
        self.error_count += 1
        if len(self.errors) < self.max_errors:
            self.errors.append(text)

    # -- records -------------------------------------------------------------------------------

    def on_schema(self, s: Schema) -> None:
        old = self.schemas.get(s.id)
        if old is not None:
            if (old.name, old.encoding, old.data) != (s.name, s.encoding, s.data):
                self.fail(f"schema id {s.id} redefined with different content ({s.name!r})")
            return
        self.schemas[s.id] = s
        if s.encoding == "protobuf":
            try:
                fds = descriptor_pb2.FileDescriptorSet.FromString(bytes(s.data))
                pool = descriptor_pool.DescriptorPool()
                for f in fds.file:
                    pool.Add(f)
                cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(s.name))
                self.compiled[s.id] = ProtobufCheck(cls)
            except Exception as exc:  # the library's DecodeError, KeyError, TypeError...
                self.fail(f"schema {s.id} {s.name!r}: not a FileDescriptorSet defining it: {exc}")
                self.compiled[s.id] = None
            return
        if s.encoding != "jsonschema":
            self.fail(
                f"schema {s.id} {s.name!r}: encoding is {s.encoding!r}, expected 'jsonschema' "
                f"or 'protobuf'"
            )
            self.compiled[s.id] = None
            return
        try:
            doc = strict_json(bytes(s.data))
        except (UnicodeDecodeError, ValueError) as exc:
            self.fail(f"schema {s.id} {s.name!r}: schema data is not valid JSON: {exc}")
            self.compiled[s.id] = None
            return
        if not isinstance(doc, dict):
            self.fail(f"schema {s.id} {s.name!r}: schema is not a JSON object")
            self.compiled[s.id] = None
            return
        try:
            cls = validator_for(doc, default=jsonschema.Draft202012Validator)
            cls.check_schema(doc)
            self.compiled[s.id] = cls(doc)
        except jsonschema.exceptions.SchemaError as exc:
            self.fail(f"schema {s.id} {s.name!r}: invalid JSON Schema: {exc.message}")
            self.compiled[s.id] = None
            return
        if self.lint_mode != "off":
            for p in foxglove_lint(doc):
                text = f"schema {s.name!r}: Foxglove cannot parse this: {p}"
                if self.lint_mode == "error":
                    self.fail(text)
                else:
                    self.warnings.append(text)

    def on_channel(self, c: Channel) -> None:
        old = self.channels.get(c.id)
        if old is not None:
            if (old.topic, old.schema_id, old.message_encoding) != (
                c.topic,
                c.schema_id,
                c.message_encoding,
            ):
                self.fail(f"channel id {c.id} redefined with different content ({c.topic})")
            return
        self.channels[c.id] = c
        problem = None
        schema = self.schemas.get(c.schema_id)
        if c.message_encoding not in ("json", "protobuf"):
            problem = f"message_encoding is {c.message_encoding!r}, expected 'json' or 'protobuf'"
        elif c.message_encoding == "protobuf" and (schema is None or schema.encoding != "protobuf"):
            problem = "a protobuf channel needs a protobuf schema"
        elif c.schema_id == 0:
            problem = "has no schema (schema_id 0); every quadsim channel needs a jsonschema"
        if problem:
            self.bad_channels[c.id] = problem
            self.fail(f"channel {c.id} {c.topic}: {problem}")

    def on_message(self, m: Message) -> None:
        self.messages += 1
        ch = self.channels.get(m.channel_id)
        if ch is None:
            self.fail(f"message at log_time {m.log_time} references unknown channel {m.channel_id}")
            return
        stats = self.topics.get(ch.id)
        if stats is None:
            schema = self.schemas.get(ch.schema_id)
            stats = TopicStats(ch.topic, schema.name if schema else "?")
            self.topics[ch.id] = stats
        stats.count += 1
        if ch.id in self.bad_channels:
            stats.invalid += 1
            return  # already reported once for the channel
        if ch.schema_id not in self.schemas:
            stats.invalid += 1
            self.fail(
                f"{ch.topic} log_time {m.log_time}: channel's schema id {ch.schema_id} "
                f"was not defined before its first message"
            )
            return
        validator = self.compiled.get(ch.schema_id)
        if validator is None:
            stats.invalid += 1
            return  # the schema itself was reported
        where = f"{ch.topic} log_time {m.log_time} (sequence {m.sequence})"
        if isinstance(validator, ProtobufCheck):
            problem = validator.check(bytes(m.data))
            if problem:
                stats.invalid += 1
                self.fail(f"{where}: {problem}")
            return
        if ch.message_encoding != "json":
            stats.invalid += 1
            self.fail(f"{where}: a {ch.message_encoding} message with a jsonschema schema")
            return
        try:
            doc = strict_json(bytes(m.data))
        except (UnicodeDecodeError, ValueError) as exc:
            stats.invalid += 1
            self.fail(f"{where}: message is not valid JSON: {exc}")
            return
        if not isinstance(doc, dict):
            stats.invalid += 1
            self.fail(f"{where}: message root is not a JSON object")
            return
        errs = sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path))
        if errs:
            stats.invalid += 1
            first = errs[0]
            more = f" (+{len(errs) - 1} more in this message)" if len(errs) > 1 else ""
            self.fail(f"{where}: {json_path(first.absolute_path)}: {first.message}{more}")

    def on_record(self, r: Any) -> None:
        if isinstance(r, Message):
            self.on_message(r)
        elif isinstance(r, Channel):
            self.on_channel(r)
        elif isinstance(r, Schema):
            self.on_schema(r)
        elif isinstance(r, Header):
            self.header = r
        elif isinstance(r, Footer):
            self.footer = r


def read_stream(path: str, limit: int, v: Validator) -> Optional[str]:
    """Feeds every record in the first `limit` bytes to `v`. Returns an error text or None."""
    with open(path, "rb") as f:
        reader = StreamReader(LimitedReader(f, limit), validate_crcs=True)
        try:
            for record in reader.records:
                v.on_record(record)
        except EndOfFile:
            pass  # the limit is on a record boundary: clean end of the flushed data
        except CRCValidationError as exc:
            return f"CRC mismatch: {exc}"
        except Exception as exc:  # noqa: BLE001 - McapError, struct.error, lz4/zstd errors
            return f"cannot decode record: {type(exc).__name__}: {exc}"
    return None


def check_summary(path: str, v: Validator) -> List[str]:
    """For a complete file: the indexed (seeking) read must agree with the sequential one."""
    problems: List[str] = []
    with open(path, "rb") as f:
        try:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
        except Exception as exc:  # noqa: BLE001
            return [f"summary unreadable: {type(exc).__name__}: {exc}"]
        if summary is None:
            return ["footer present but the file has no summary section"]
        seen: Dict[int, int] = {cid: st.count for cid, st in v.topics.items()}
        if summary.statistics is not None:
            st = summary.statistics
            if st.message_count != v.messages:
                problems.append(
                    f"summary statistics say {st.message_count} messages, "
                    f"{v.messages} were read"
                )
            for cid, n in st.channel_message_counts.items():
                if seen.get(cid, 0) != n:
                    topic = v.channels[cid].topic if cid in v.channels else f"channel {cid}"
                    problems.append(
                        f"{topic}: summary statistics say {n} messages, {seen.get(cid, 0)} "
                        f"were read"
                    )
        indexed: Dict[int, int] = {}
        try:
            for _schema, channel, _message in reader.iter_messages(log_time_order=False):
                indexed[channel.id] = indexed.get(channel.id, 0) + 1
        except Exception as exc:  # noqa: BLE001
            problems.append(f"indexed read failed: {type(exc).__name__}: {exc}")
            return problems
        for cid in sorted(set(indexed) | set(seen)):
            if indexed.get(cid, 0) != seen.get(cid, 0):
                topic = v.channels[cid].topic if cid in v.channels else f"channel {cid}"
                problems.append(
                    f"{topic}: the chunk indexes reach {indexed.get(cid, 0)} messages, the "
                    f"sequential read found {seen.get(cid, 0)}"
                )
    return problems


def parse_expect(values: List[str]) -> List[Tuple[str, int]]:
    out = []
    for item in values:
        topic, sep, count = item.rpartition(":")
        if not sep or not topic or not count.isdigit():
            raise argparse.ArgumentTypeError(
                f"--expect-topic wants TOPIC:COUNT (COUNT a non-negative integer), got {item!r}"
            )
        out.append((topic, int(count)))
    return out


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        prog="validate_mcap.py",
        description="Validate a quadsim MCAP log: json messages against their embedded jsonschema, "
        "protobuf messages against their embedded FileDescriptorSet.",
    )
    ap.add_argument("file", metavar="FILE")
    ap.add_argument(
        "--allow-unfinished",
        action="store_true",
        help="accept a file without summary/footer (killed writer): validate the complete "
        "records before the cut and report how many messages were read",
    )
    ap.add_argument(
        "--expect-topic",
        action="append",
        default=[],
        metavar="TOPIC:COUNT",
        help="require exactly COUNT messages on TOPIC (repeatable)",
    )
    ap.add_argument(
        "--max-errors", type=int, default=10, metavar="N", help="detailed errors to print (10)"
    )
    ap.add_argument(
        "--foxglove-lint",
        choices=["warn", "error", "off"],
        default="warn",
        help="check that Foxglove can parse every embedded schema (default: warn)",
    )
    args = ap.parse_args(argv)
    try:
        expects = parse_expect(args.expect_topic)
    except argparse.ArgumentTypeError as exc:
        ap.error(str(exc))

    path = args.file
    name = os.path.basename(path)
    if not os.path.isfile(path):
        print(f"FAIL {path}: no such file", file=sys.stderr)
        return 1
    try:
        fr = scan_framing(path)
    except (OSError, ValueError) as exc:
        print(f"FAIL {path}: {exc}", file=sys.stderr)
        return 1

    v = Validator(max_errors=args.max_errors, lint_mode=args.foxglove_lint)
    read_error = read_stream(path, fr.good_end, v)
    fatal: List[str] = []
    if read_error:
        fatal.append(read_error)
    if v.header is None:
        fatal.append("no Header record at the start of the file")

    # -- report --------------------------------------------------------------------------------
    state = "complete" if fr.complete else "UNFINISHED (no footer/summary)"
    print(
        f"{name}: {fr.file_size} bytes, {state}; {fr.chunks} chunk(s), "
        f"{v.messages} message(s) on {len(v.channels)} channel(s)"
    )
    if v.header is not None:
        print(f"  header: profile={v.header.profile!r} library={v.header.library!r}")
    width = max([len(st.topic) for st in v.topics.values()] + [5])
    for cid, ch in sorted(v.channels.items(), key=lambda kv: kv[1].topic):
        st = v.topics.get(cid) or TopicStats(ch.topic, v.schemas[ch.schema_id].name
                                             if ch.schema_id in v.schemas else "?")
        mark = "ok" if st.invalid == 0 else f"{st.invalid} INVALID"
        print(f"  {st.topic:<{width}}  {st.count:>8}  {st.schema_name}  {mark}")

    for w in v.warnings:
        print(f"WARNING {w}")

    if fr.complete:
        if fr.tail:
            fatal.append(fr.tail)
        if not read_error:
            fatal.extend(check_summary(path, v))
    else:
        cut = (
            f"file is unfinished: {fr.tail}; {v.messages} message(s) in the "
            f"{fr.records} complete record(s) before byte {fr.good_end} of {fr.file_size}"
        )
        if args.allow_unfinished:
            print(f"NOTE {cut} were read; the incomplete tail was ignored (--allow-unfinished)")
        else:
            fatal.append(
                f"{cut}. No footer or summary: readers that need them reject this file "
                f"(a killed writer?). Re-run with --allow-unfinished to validate the flushed part."
            )

    for topic, want in expects:
        got = sum(st.count for st in v.topics.values() if st.topic == topic)
        if got != want:
            fatal.append(f"--expect-topic {topic}: expected {want} message(s), found {got}")

    sys.stdout.flush()  # keep stdout and stderr in order when both go to one log
    if v.errors:
        print(f"{v.error_count} validation error(s); first {len(v.errors)}:", file=sys.stderr)
        for e in v.errors:
            print(f"  {e}", file=sys.stderr)
    for e in fatal:
        print(f"ERROR {e}", file=sys.stderr)

    sys.stderr.flush()
    ok = v.error_count == 0 and not fatal
    print(f"{'PASS' if ok else 'FAIL'} {name}: {v.messages} message(s) read")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
