#!/usr/bin/env python3
"""Reads a deltaloop MCAP trace with the independent Python `mcap` reader (pip install mcap) and checks
its channels, their JSON Schemas and the message count.

usage: check_mcap.py FILE ROWS [MESSAGES]   (ROWS: the trace's rows, i.e. control periods traced;
MESSAGES: the messages the file should hold in all, as the writer counted them)
Exit 0 and 'ok ...' when the file holds /joint1../joint3 with ROWS messages each (and MESSAGES in all, if
given), every channel has a JSON Schema that parses, every message is JSON holding its schema's required
keys; exit 1 naming what is wrong;
exit 77 when the mcap package is missing (the caller skips, printing why)."""
import json
import sys

try:
    from mcap.reader import make_reader
except ImportError as e:  # the caller skips on 77
    print(f"skip: the Python mcap package is missing ({e}); python3 -m pip install mcap")
    sys.exit(77)


def main() -> int:
    path, rows = sys.argv[1], int(sys.argv[2])
    want_total = int(sys.argv[3]) if len(sys.argv) > 3 else None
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
        for cid, c in summary.channels.items():
            if c.message_encoding != "json" or c.schema_id not in schemas:
                print(f"channel {c.topic}: encoding {c.message_encoding}, schema {c.schema_id}")
                return 1
            topics[c.topic] = 0
        total = 0
        for schema, channel, message in reader.iter_messages():
            doc = json.loads(message.data)
            missing = [k for k in schemas[channel.schema_id].get("required", []) if k not in doc]
            if missing:
                print(f"{channel.topic}: message {message.sequence} lacks {missing}")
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
        if "/events" not in topics:
            print("no /events channel")
            return 1
        print(f"ok {total} messages on {len(topics)} channels: {sorted(topics)}")
        return 0


sys.exit(main())
