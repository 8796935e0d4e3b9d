#!/usr/bin/env python3
"""An independent client of the live view (tests/tests/live.rs drives it).

It speaks the Foxglove WebSocket protocol (https://github.com/foxglove/ws-protocol, subprotocol
"foxglove.sdk.v1") over the `websockets` package, written from the protocol's specification and
sharing no code with the server:

* text frames are JSON with an "op": the server's "serverInfo" comes first, then "advertise"
  (channels: id, topic, encoding, schemaName, schemaEncoding, schema);
* the client sends {"op": "subscribe", "subscriptions": [{"id", "channelId"}]} and
  {"op": "unsubscribe", "subscriptionIds": [...]};
* binary frames: opcode 0x01 (message data): uint32 subscription id, uint64 log time (ns),
  payload (little endian); opcode 0x02 (time): uint64 timestamp.

Modes:
  watch   connect (retrying until the server is up), check serverInfo, wait for the channels,
          subscribe to --topics ("all": every advertised channel), keep every message for
          --seconds, unsubscribe, close; then decode every payload against its advertised
          schema (JSON schema, or protobuf from the advertised FileDescriptorSet) and report, per topic, the messages, the sequence numbers
          (`seq` of the quadsim messages), the gaps and the rate. --sessions N does it N times
          (leave and come back).
  stall   connect, subscribe to every channel, then never read again for --seconds (a slow
          client): the server must drop for it, never wait for it. With --resume-after S it
          reads again after S seconds and reports the states that still reach it.

The report is one JSON object on stdout.
"""

import argparse
import asyncio
import base64
import json
import struct
import sys
import time

import jsonschema
import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01
OP_TIME = 0x02


async def connect(url, wait_s, **kwargs):
    """Connects, retrying while the server is not up yet (the recorder starts it)."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return await websockets.connect(
                url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=2, **kwargs
            )
        except (OSError, websockets.exceptions.InvalidHandshake, asyncio.TimeoutError):
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)


async def handshake(ws, topics, wait_s):
    """serverInfo first, then advertisements until every wanted topic is advertised."""
    first = json.loads(await asyncio.wait_for(ws.recv(), wait_s))
    if first.get("op") != "serverInfo":
        raise SystemExit(f"the first message is not serverInfo: {first}")
    channels = {}
    deadline = time.monotonic() + wait_s
    while True:
        have = {c["topic"] for c in channels.values()}
        if topics != "all" and set(topics) <= have:
            break
        left = deadline - time.monotonic()
        if left <= 0:
            if topics == "all" and channels:
                break
            raise SystemExit(f"not advertised within {wait_s} s: {set(topics) - have}")
        try:
            frame = await asyncio.wait_for(ws.recv(), min(left, 0.5 if topics == "all" else left))
        except asyncio.TimeoutError:
            if topics == "all" and channels:
                break  # every channel is advertised at once; none came for 0.5 s
            continue
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                for c in msg["channels"]:
                    channels[c["id"]] = c
            elif msg.get("op") == "unadvertise":
                for i in msg["channelIds"]:
                    channels.pop(i, None)
    return first, channels


class ProtobufCheck:
    """Decodes a protobuf payload (a one-vehicle message, `/tf`, or a fleet message); a fleet
    message must hold vehicle 0 (as every entry's index)."""

    def __init__(self, cls):
        self.cls = cls

    def iter_errors(self, payload):
        try:
            msg = self.cls.FromString(payload)
        except Exception as e:  # the library's DecodeError and friends
            return [f"not a {self.cls.DESCRIPTOR.full_name}: {e}"]
        # Every byte is a declared field: the message re-encodes to the same bytes (the
        # recorder writes the canonical form; an undeclared field would be kept as unknown).
        msg.DiscardUnknownFields()
        if msg.SerializeToString() != payload:
            return ["does not re-encode to the same bytes (fields the descriptor does not declare?)"]
        entries = getattr(msg, "entries", None)
        if entries is not None and 0 not in {e.vehicle for e in entries}:
            return ["no entry of vehicle 0"]
        self.last = msg
        return []


def validators(channels):
    """A checker per channel: a JSON-schema validator, or a protobuf decoder from the
    advertised FileDescriptorSet."""
    out = {}
    for cid, c in channels.items():
        if c.get("schemaEncoding") == "jsonschema" and c.get("encoding") == "json":
            schema = json.loads(c["schema"])
            cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
            cls.check_schema(schema)
            out[cid] = cls(schema)
        elif c.get("schemaEncoding") == "protobuf" and c.get("encoding") == "protobuf":
            # A serialized FileDescriptorSet, in base64: a message class built from it alone.
            fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(c["schema"], validate=True))
            pool = descriptor_pool.DescriptorPool()
            for f in fds.file:
                pool.Add(f)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(c["schemaName"]))
            out[cid] = ProtobufCheck(cls)
        else:
            raise SystemExit(f"unexpected encodings on {c['topic']}: {c}")
    return out


async def watch(args):
    sessions = []
    for _ in range(args.sessions):
        ws = await connect(args.url, args.connect_wait)
        t_connected = time.monotonic()
        info, channels = await handshake(ws, args.topics, args.connect_wait)
        wanted = [cid for cid, c in channels.items() if args.topics == "all" or c["topic"] in args.topics]
        subs = {i + 1: cid for i, cid in enumerate(wanted)}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sid, "channelId": cid} for sid, cid in subs.items()]}))
        t_subscribed = time.monotonic()
        frames = []  # (subscription id, log time, wall time, payload): decoded after the window
        times = 0
        # The window starts at the first message of --window-from (the flight may start after
        # the server, which is up from before the flight), or at the subscription.
        start_sids = {sid for sid, cid in subs.items() if channels[cid]["topic"] == args.window_from}
        started = not start_sids
        end = t_subscribed + (args.seconds if started else args.connect_wait + args.seconds)
        closed = None
        server_time = None  # the server's clock (simulated time, ns) at the window's end
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                frame = await asyncio.wait_for(ws.recv(), left)
            except asyncio.TimeoutError:
                break
            except websockets.exceptions.ConnectionClosed as e:
                closed = str(e)
                break
            if isinstance(frame, bytes):
                if frame[0] == OP_MESSAGE_DATA:
                    sid, log_time = struct.unpack_from("<IQ", frame, 1)
                    payload = None if args.count_only else frame[13:]
                    now = time.monotonic()
                    if not started and sid in start_sids:
                        started = True
                        t_subscribed = now
                        end = now + args.seconds
                    frames.append((sid, log_time, now, payload))
                elif frame[0] == OP_TIME:
                    times += 1
                    if started:
                        (server_time,) = struct.unpack_from("<Q", frame, 1)
        t_window = time.monotonic() - t_subscribed
        if closed is None:
            await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": list(subs)}))
            await ws.close()
        session = report(info, channels, subs, frames, times, t_window,
                         t_subscribed - t_connected, closed)
        session["server_time_end_ns"] = server_time
        sessions.append(session)
        await asyncio.sleep(args.pause)
    return {"sessions": sessions}


def report(info, channels, subs, frames, times, window_s, handshake_s, closed):
    checks = validators(channels)
    topics = {}
    for sid, cid in subs.items():
        c = channels[cid]
        topics[c["topic"]] = {"channel": cid, "encoding": c["encoding"], "schema_name": c["schemaName"],
                              "schema_encoding": c.get("schemaEncoding"), "messages": 0, "decoded": 0,
                              "invalid": [], "seqs": [], "log_times": [], "first_wall": None, "last_wall": None}
    unknown = 0
    for sid, log_time, wall, payload in frames:
        cid = subs.get(sid)
        if cid is None:
            unknown += 1
            continue
        t = topics[channels[cid]["topic"]]
        t["messages"] += 1
        t["log_times"].append(log_time)
        t["first_wall"] = wall if t["first_wall"] is None else t["first_wall"]
        t["last_wall"] = wall
        v = checks[cid]
        if payload is None:
            continue
        if isinstance(v, ProtobufCheck):
            errors = v.iter_errors(payload)
            msg = None
            if not errors:
                # The one-vehicle messages carry `seq` (not `/tf`'s foxglove.FrameTransform);
                # the fleet messages carry `seq` and an entry per vehicle.
                msg = {"seq": getattr(v.last, "seq", None)}
                if hasattr(v.last, "entries"):
                    t.setdefault("entries", set()).update(e.vehicle for e in v.last.entries)
        else:
            try:
                msg = json.loads(payload)
                errors = [e.message for e in v.iter_errors(msg)]
            except ValueError as e:
                errors = [f"not JSON: {e}"]
        if errors:
            if len(t["invalid"]) < 5:
                t["invalid"].append(errors[:3])
            continue
        t["decoded"] += 1
        if isinstance(msg, dict) and isinstance(msg.get("seq"), int):
            t["seqs"].append(msg["seq"])
    for t in topics.values():
        seqs = t.pop("seqs")
        logs = t.pop("log_times")
        t["first_seq"] = seqs[0] if seqs else None
        t["last_seq"] = seqs[-1] if seqs else None
        t["distinct_seqs"] = len(set(seqs))
        t["in_order"] = all(a < b for a, b in zip(seqs, seqs[1:]))
        steps = sorted({b - a for a, b in zip(seqs, seqs[1:])})
        t["seq_steps"] = steps[:10]
        if "entries" in t:
            t["vehicles"] = sorted(t.pop("entries"))
        t["first_log_time"] = logs[0] if logs else None
        t["last_log_time"] = logs[-1] if logs else None
        span = (t["last_wall"] - t["first_wall"]) if t["messages"] > 1 else 0.0
        t["rate_hz"] = (t["messages"] - 1) / span if span > 0 else 0.0
        t.pop("first_wall")
        t.pop("last_wall")
    return {"server_info": info, "advertised": sorted(c["topic"] for c in channels.values()),
            "window_s": window_s, "handshake_s": handshake_s, "time_messages": times,
            "unknown_subscription": unknown, "closed_by_server": closed, "topics": topics}


async def stall(args):
    # A reader that stops reading: the library's receive queue holds 1 frame, then the socket
    # is no longer read (TCP backpressure reaches the server).
    ws = await connect(args.url, args.connect_wait, max_queue=1)
    info, channels = await handshake(ws, "all", args.connect_wait)
    subs = {i + 1: cid for i, cid in enumerate(channels)}
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": sid, "channelId": cid} for sid, cid in subs.items()]}))
    print(json.dumps({"stalling": True, "channels": len(channels)}), flush=True)
    await asyncio.sleep(args.resume_after if args.resume_after is not None else args.seconds)
    out = {"server_info": info, "subscribed": len(channels)}
    if args.resume_after is None:
        return out
    # Then read again until the server closes (or --seconds in all): the states that reach it.
    state = [sid for sid, cid in subs.items() if channels[cid]["topic"] == "/quadsim/state"]
    checks = validators(channels)
    seqs = []
    end = time.monotonic() + max(0.0, args.seconds - args.resume_after)
    while True:
        left = end - time.monotonic()
        if left <= 0:
            break
        try:
            frame = await asyncio.wait_for(ws.recv(), left)
        except (asyncio.TimeoutError, websockets.exceptions.ConnectionClosed):
            break
        if isinstance(frame, bytes) and frame[0] == OP_MESSAGE_DATA:
            (sid,) = struct.unpack_from("<I", frame, 1)
            if sid in state:
                # The state is protobuf (quadsim.VehicleState) or, from an older recorder, JSON.
                check = checks[subs[sid]]
                if isinstance(check, ProtobufCheck):
                    seqs.append(check.cls.FromString(frame[13:]).seq)
                else:
                    seqs.append(json.loads(frame[13:])["seq"])
    out["states"] = len(seqs)
    out["distinct_states"] = len(set(seqs))
    out["first_seq"] = seqs[0] if seqs else None
    out["last_seq"] = seqs[-1] if seqs else None
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["watch", "stall"])
    p.add_argument("--url", required=True, help="e.g. ws://127.0.0.1:8765")
    p.add_argument("--topics", default="all", help="comma-separated topics, or all")
    p.add_argument("--seconds", type=float, default=3.0, help="subscription window (stall: how long)")
    p.add_argument("--sessions", type=int, default=1, help="connect this many times in turn")
    p.add_argument("--pause", type=float, default=0.5, help="seconds between sessions")
    p.add_argument("--connect-wait", type=float, default=15.0, help="seconds to wait for the server")
    p.add_argument("--window-from", default=None, metavar="TOPIC",
                   help="watch: the window starts at the first message of TOPIC (default: at the subscription)")
    p.add_argument("--resume-after", type=float, default=None,
                   help="stall: read again after this many seconds, until the server closes")
    p.add_argument("--count-only", action="store_true",
                   help="keep no payloads and decode nothing (long runs): counts and rates only")
    args = p.parse_args()
    if args.topics != "all":
        args.topics = [t for t in args.topics.split(",") if t]
    out = asyncio.run(watch(args) if args.mode == "watch" else stall(args))
    print(json.dumps(out))


if __name__ == "__main__":
    sys.exit(main())
