"""Reads a `safecast demos` dataset with Hugging Face `datasets` and `pyarrow` and checks it
against LeRobot v2.1's expectations. Usage: demos_reader_check.py DATASET_DIR. Prints one JSON
summary line; exits non-zero with a message on the first mismatch."""

import io
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from datasets import load_dataset

# Keys LeRobot v2.1 reads from meta/info.json.
INFO_KEYS = [
    "codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
    "total_videos", "total_chunks", "chunks_size", "fps", "splits", "data_path",
    "video_path", "features",
]
TOL = 1e-5


def fail(msg):
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def jsonl(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def stats_of(array, image):
    """LeRobot's get_feature_stats over all frames (images: per channel, scaled to [0, 1])."""
    a = np.asarray(array, dtype=np.float64)
    if image:
        a = a.transpose(0, 3, 1, 2) / 255.0  # N, C, H, W
        axes = (0, 2, 3)
        out = {k: getattr(np, k)(a, axis=axes)[:, None, None] for k in ("min", "max", "mean", "std")}
    else:
        if a.ndim == 1:
            a = a[:, None]
        out = {k: getattr(np, k)(a, axis=0) for k in ("min", "max", "mean", "std")}
    out["count"] = np.array([len(array)])
    return out


def main():
    from PIL import Image

    root = Path(sys.argv[1])
    info = json.loads((root / "meta/info.json").read_text())
    missing = [k for k in INFO_KEYS if k not in info]
    if missing:
        fail(f"info.json lacks {missing}")
    if info["codebase_version"] != "v2.1" or info["robot_type"] != "panda":
        fail(f"codebase_version/robot_type {info['codebase_version']}/{info['robot_type']}")
    episodes = jsonl(root / "meta/episodes.jsonl")
    tasks = {t["task_index"]: t["task"] for t in jsonl(root / "meta/tasks.jsonl")}
    stats = {s["episode_index"]: s["stats"] for s in jsonl(root / "meta/episodes_stats.jsonl")}
    if info["total_episodes"] != len(episodes) or info["total_tasks"] != len(tasks):
        fail("totals in info.json disagree with episodes.jsonl / tasks.jsonl")
    features = info["features"]
    h, w, c = features["image"]["shape"]
    frames = 0
    checked_stats = 0
    for ep in episodes:
        e = ep["episode_index"]
        path = root / info["data_path"].format(
            episode_chunk=e // info["chunks_size"], episode_index=e)
        ds = load_dataset("parquet", data_files=str(path), split="train")
        if len(ds) != ep["length"]:
            fail(f"episode {e}: {len(ds)} rows, episodes.jsonl says {ep['length']}")
        if set(ds.column_names) != set(features):
            fail(f"episode {e}: columns {sorted(ds.column_names)} vs features {sorted(features)}")
        # The vectors are plain parquet lists; the `huggingface` metadata makes them fixed-length
        # sequences of float32, as LeRobot's features ask.
        for key in ("state", "actions", "privileged_objects"):
            if key in features:
                ft, n = ds.features[key], features[key]["shape"][0]
                if getattr(ft, "length", None) != n or str(getattr(ft, "feature", "")).find("float32") < 0:
                    fail(f"episode {e}: {key} is {ft!r}, not a float32 sequence of length {n}")
        # datasets decodes the image columns as PIL images (Image feature from the metadata).
        first = ds[0]
        for cam in ("image", "wrist_image"):
            img = np.asarray(first[cam])
            if img.shape != (h, w, c) or img.dtype != np.uint8:
                fail(f"episode {e}: {cam} decodes to {img.shape} {img.dtype}")
        table = pq.read_table(path)
        cols = {name: table.column(name).to_pylist() for name in table.column_names}
        state = np.asarray(cols["state"], dtype=np.float32)
        actions = np.asarray(cols["actions"], dtype=np.float32)
        if state.shape != (len(ds), 8) or actions.shape != (len(ds), 7):
            fail(f"episode {e}: state {state.shape}, actions {actions.shape}")
        if cols["episode_index"] != [e] * len(ds) or cols["frame_index"] != list(range(len(ds))):
            fail(f"episode {e}: episode_index / frame_index columns")
        if cols["index"] != list(range(frames, frames + len(ds))):
            fail(f"episode {e}: global index does not continue from {frames}")
        if tasks[cols["task_index"][0]] != ep["tasks"][0]:
            fail(f"episode {e}: task_index does not name the episode's task")
        ts = np.asarray(cols["timestamp"], dtype=np.float64)
        if np.max(np.abs(ts - np.arange(len(ds)) / info["fps"])) > 1e-4:
            fail(f"episode {e}: timestamps are not frame_index / fps")
        decoded = {
            cam: np.stack([np.asarray(Image.open(io.BytesIO(v["bytes"])).convert("RGB"))
                           for v in cols[cam]])
            for cam in ("image", "wrist_image")
        }
        for key, ft in features.items():
            image = ft["dtype"] == "image"
            data = decoded[key] if image else cols[key]
            want = stats_of(data, image)
            got = stats[e][key]
            for k, v in want.items():
                g = np.asarray(got[k], dtype=np.float64)
                if g.shape != v.shape or np.max(np.abs(g - v)) > TOL:
                    fail(f"episode {e}: stats {key}.{k} {g.ravel()[:4]} vs recomputed {v.ravel()[:4]}")
            checked_stats += 1
        frames += len(ds)
    if frames != info["total_frames"]:
        fail(f"{frames} frames read, info.json says {info['total_frames']}")
    print(json.dumps({"episodes": len(episodes), "frames": frames, "tasks": len(tasks),
                      "stats_checked": checked_stats, "image_shape": [h, w, c]}))


if __name__ == "__main__":
    main()
