#!/usr/bin/env python3
"""Reads a deltaloop MCAP trace with the independent Python `mcap` reader (pip install mcap) and checks
its channels, their JSON Schemas and the message count.

usage: check_mcap.py FILE ROWS [MESSAGES [COUNTS]]   (ROWS: the trace's rows, i.e. control periods
traced; MESSAGES: the messages the file should hold in all, as the writer counted them; COUNTS: a JSON
object of topic -> the messages that topic should hold)
Exit 0 and 'ok ...' when the file holds /joint1../joint3 with ROWS messages each (and MESSAGES in all, if
given, and each topic of COUNTS its count), every channel has a JSON Schema that parses, every message is
JSON holding its schema's required keys; in a streamed trace (one with /board/control/step), the
per-period channels have their schemas (/board/plant/step deltaloop.PlantStep, /board/NODE/step
deltaloop.BoardStep, /link/FROM_TO/frame deltaloop.FrameHop), every step a whole step_ns >= 0 and a
board's hop_ns a whole number exactly where it had an input (input_period), every frame a whole
hop_ns >= 0; exit 1 naming what is wrong;
exit 77 when the mcap package is missing (the caller skips, printing why)."""
import json
import sys

try:
    from mcap.reader import make_reader
except ImportError as e:  # the caller skips on 77
    print(f"skip: the Python mcap package is missing ({e}); python3 -m pip install mcap")
    sys.exit(77)


BOARDS = ("encoder", "control", "dac")
LINKS = ("plant_encoder", "encoder_control", "control_dac", "dac_plant")


def whole(v) -> bool:
    """A JSON integer >= 0 (not a bool, not a float)."""
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def timing_problem(topic: str, doc: dict):
    """What is wrong with a per-period timing message, if anything (None: nothing)."""
    if topic.startswith("/board/") and topic.endswith("/step"):
        if not whole(doc.get("step_ns")):
            return f"step_ns {doc.get('step_ns')!r} is not a whole number of ns"
        if topic != "/board/plant/step":
            has_input = doc.get("input_period") is not None
            hop = doc.get("hop_ns")
            if has_input != whole(hop) or (not has_input and hop is not None):
                return f"hop_ns {hop!r} with input_period {doc.get('input_period')!r}"
    if topic.startswith("/link/") and topic.endswith("/frame"):
        if not whole(doc.get("hop_ns")) or not whole(doc.get("seq")):
            return f"hop_ns {doc.get('hop_ns')!r}, seq {doc.get('seq')!r}"
    return None


def main() -> int:
    path, rows = sys.argv[1], int(sys.argv[2])
    want_total = int(sys.argv[3]) if len(sys.argv) > 3 else None
    want_counts = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            print("no summary section")
            return 1
        schemas = {}
        for sid, s in summary.schemas.items():
            if s.encoding != "jsonschema":
                print(f"schema {s.name}: encoding {s.encoding}, not jsonschema")
                return 1
            doc = json.loads(s.data)
            if doc.get("type") != "object" or "properties" not in doc:
                print(f"schema {s.name}: not an object schema")
                return 1
            schemas[sid] = doc
        topics = {}
        schema_of = {}
        for cid, c in summary.channels.items():
            if c.message_encoding != "json" or c.schema_id not in schemas:
                print(f"channel {c.topic}: encoding {c.message_encoding}, schema {c.schema_id}")
                return 1
            topics[c.topic] = 0
            schema_of[c.topic] = summary.schemas[c.schema_id].name
        if "/board/control/step" in topics:
            wanted = {"/board/plant/step": "deltaloop.PlantStep"}
            wanted.update({f"/board/{b}/step": "deltaloop.BoardStep" for b in BOARDS})
            wanted.update({f"/link/{l}/frame": "deltaloop.FrameHop" for l in LINKS})
            wanted["/plant/latch"] = "deltaloop.Latch"
            for topic, name in wanted.items():
                if schema_of.get(topic) != name:
                    print(f"{topic}: schema {schema_of.get(topic)!r}, {name} expected")
                    return 1
            for name, keys in (
                ("deltaloop.BoardStep", ("step_ns", "hop_ns")),
                ("deltaloop.PlantStep", ("step_ns",)),
                ("deltaloop.FrameHop", ("seq", "hop_ns")),
            ):
                props = schemas_by_name(summary, name)
                if any(k not in props for k in keys):
                    print(f"schema {name}: {sorted(props)} lacks one of {keys}")
                    return 1
        total = 0
        for schema, channel, message in reader.iter_messages():
            doc = json.loads(message.data)
            missing = [k for k in schemas[channel.schema_id].get("required", []) if k not in doc]
            if missing:
                print(f"{channel.topic}: message {message.sequence} lacks {missing}")
                return 1
            problem = timing_problem(channel.topic, doc)
            if problem is not None:
                print(f"{channel.topic}: message {message.sequence}: {problem}")
                return 1
            topics[channel.topic] += 1
            total += 1
        stats = summary.statistics
        if stats is not None and stats.message_count != total:
            print(f"statistics say {stats.message_count} messages, {total} read")
            return 1
        for j in (1, 2, 3):
            if topics.get(f"/joint{j}") != rows:
                print(f"/joint{j}: {topics.get(f'/joint{j}')} messages, {rows} expected")
                return 1
        if want_total is not None and total != want_total:
            print(f"{total} messages read, {want_total} expected")
            return 1
        for topic, n in want_counts.items():
            if topics.get(topic) != n:
                print(f"{topic}: {topics.get(topic)} messages, {n} expected")
                return 1
        if "/events" not in topics:
            print("no /events channel")
            return 1
        print(f"ok {total} messages on {len(topics)} channels: {sorted(topics)}")
        return 0


def schemas_by_name(summary, name: str) -> dict:
    """The properties of the schema called `name`."""
    for s in summary.schemas.values():
        if s.name == name:
            return json.loads(s.data).get("properties", {})
    return {}


sys.exit(main())
