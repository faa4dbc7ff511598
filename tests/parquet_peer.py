"""Writes LeRobot-shaped parquet files with pyarrow under many writer settings, for
tests/parquet.rs. Usage: parquet_peer.py write OUT_DIR | read FILE.

`write` makes one file per setting (compression, dictionary, data page version, list type,
page and row-group size) and prints one JSON line per file: its name, the settings and the
values every column holds, so the Rust reader's output can be compared exactly.
`read` opens a file with pyarrow and prints its columns as JSON (for the other direction).
"""

import json
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq


def table(n, fixed):
    image = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    vec = (lambda d: pa.list_(pa.float32(), d)) if fixed else (lambda d: pa.list_(pa.float32()))
    rows = range(n)
    cols = {
        # Repeating bytes so a dictionary has something to find.
        "image": pa.array([{"bytes": bytes([r % 3]) * (5 + r % 3), "path": None} for r in rows],
                          type=image),
        "wrist_image": pa.array([{"bytes": bytes([200, r % 256]) * 40, "path": None} for r in rows],
                                type=image),
        "state": pa.array([[float(r % 4) + k / 8 for k in range(8)] for r in rows], type=vec(8)),
        "actions": pa.array([[-(r % 5) / 2 + k for k in range(7)] for r in rows], type=vec(7)),
        "timestamp": pa.array([r / 10 for r in rows], type=pa.float32()),
        "frame_index": pa.array(list(rows), type=pa.int64()),
        "episode_index": pa.array([0] * n, type=pa.int64()),
        "index": pa.array([1000 + r for r in rows], type=pa.int64()),
        "task_index": pa.array([r % 2 for r in rows], type=pa.int64()),
    }
    return pa.table(cols)


def settings():
    for compression in ["NONE", "SNAPPY", "ZSTD"]:
        for dictionary in [True, False]:
            for page_version in ["1.0", "2.0"]:
                yield dict(compression=compression, use_dictionary=dictionary,
                           data_page_version=page_version, fixed=False, small=False)
    # Many small pages and row groups, a dictionary that overflows into PLAIN pages, and
    # arrow's fixed-size lists.
    for page_version in ["1.0", "2.0"]:
        yield dict(compression="SNAPPY", use_dictionary=True, data_page_version=page_version,
                   fixed=True, small=True)


def write(out):
    out.mkdir(parents=True, exist_ok=True)
    n = 150
    for k, s in enumerate(settings()):
        t = table(n, s["fixed"])
        name = f"peer_{k:02d}.parquet"
        kwargs = dict(compression=s["compression"], use_dictionary=s["use_dictionary"],
                      data_page_version=s["data_page_version"])
        if s["small"]:
            kwargs.update(data_page_size=256, dictionary_pagesize_limit=64, row_group_size=40,
                          write_batch_size=16)
        pq.write_table(t, out / name, **kwargs)
        values = {c: t.column(c).to_pylist() for c in t.column_names}
        values["image"] = [v["bytes"].hex() for v in values["image"]]
        values["wrist_image"] = [v["bytes"].hex() for v in values["wrist_image"]]
        meta = pq.ParquetFile(out / name).metadata
        print(json.dumps({"file": name, "settings": s, "row_groups": meta.num_row_groups,
                          "values": values}))


def read(path):
    t = pq.read_table(path)
    values = {c: t.column(c).to_pylist() for c in t.column_names}
    for cam in ("image", "wrist_image"):
        if cam in values:
            values[cam] = [None if v is None else v["bytes"].hex() for v in values[cam]]
    types = {f.name: str(f.type) for f in t.schema}
    print(json.dumps({"rows": t.num_rows, "types": types, "values": values}))


if __name__ == "__main__":
    if sys.argv[1] == "write":
        write(Path(sys.argv[2]))
    else:
        read(Path(sys.argv[2]))
