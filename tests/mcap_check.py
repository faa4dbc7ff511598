#!/usr/bin/env python3
"""Opens a safecast rollout with Python's `mcap` reader and prints, as one JSON object, what it
sees: channels (topic, encodings, schema, message count), metadata records, and the decoded
hidden-state stamps (layout in docs/record.md). Used by tests/record_interop.rs.

    python tests/mcap_check.py FILE.mcap
"""

import base64
import json
import struct
import sys

from mcap.reader import make_reader


def decode_hidden(data: bytes):
    step, inference, dtype, ndim, _ = struct.unpack_from("<IIBBH", data, 0)
    dims = list(struct.unpack_from("<" + "I" * ndim, data, 12))
    n = 1
    for d in dims:
        n *= d
    fmt = "<" + ("f" if dtype == 0 else "e") * n
    values = struct.unpack_from(fmt, data, 12 + 4 * ndim)
    return {"step": step, "inference": inference, "shape": dims, "first": values[0] if values else None}


def main(path: str) -> None:
    out = {"channels": {}, "metadata": {}, "hidden": [], "steps": [], "images": {}}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = summary.schemas if summary else {}
        for ch in (summary.channels.values() if summary else []):
            schema = schemas.get(ch.schema_id)
            out["channels"][ch.topic] = {
                "message_encoding": ch.message_encoding,
                "schema_name": schema.name if schema else None,
                "schema_encoding": schema.encoding if schema else None,
                "count": 0,
            }
        for schema, channel, message in reader.iter_messages():
            out["channels"][channel.topic]["count"] += 1
            if channel.topic == "/rollout/hidden":
                out["hidden"].append(decode_hidden(message.data))
            elif channel.topic == "/rollout/step":
                out["steps"].append(json.loads(message.data)["step"])
            elif channel.topic.startswith("/camera/"):
                msg = json.loads(message.data)
                raw = base64.b64decode(msg["data"])
                out["images"].setdefault(channel.topic, []).append(
                    {
                        "format": msg.get("format", msg.get("encoding")),
                        "bytes": len(raw),
                        "png": raw[1:4] == b"PNG",
                        "jpeg": raw[:2] == b"\xff\xd8",
                    }
                )
        out["compression"] = sorted({ci.compression for ci in (summary.chunk_indexes if summary else [])})
        for m in reader.iter_metadata():
            out["metadata"][m.name] = dict(m.metadata)
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
