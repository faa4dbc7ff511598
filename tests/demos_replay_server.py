"""An openpi-protocol websocket server that replays one `safecast demos` episode and checks what
the client sends against it.

    demos_replay_server.py --parquet EPISODE.parquet --report REPORT.json --port 0

Request k is answered with row k's `actions` (float32 [1, 7]). Each request's
`observation/image`, `observation/wrist_image` and `observation/state` are compared with row k's
decoded `image`, `wrist_image` PNGs and `state`, exactly (bytes and float32 bits). After every
request the report is rewritten: {"requests", "rows", "image_equal", "wrist_equal",
"state_equal", "first_mismatch"}.
"""

import argparse
import asyncio
import io
import json

import numpy as np
import pyarrow.parquet as pq
import websockets
import websockets.asyncio.server
from openpi_client import msgpack_numpy
from PIL import Image


def main_args():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parquet", required=True)
    ap.add_argument("--report", required=True)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=0)
    return ap.parse_args()


def load(path):
    t = pq.read_table(path).to_pydict()
    dec = lambda v: np.asarray(Image.open(io.BytesIO(v["bytes"])).convert("RGB"))
    return {
        "image": [dec(v) for v in t["image"]],
        "wrist_image": [dec(v) for v in t["wrist_image"]],
        "state": np.asarray(t["state"], dtype=np.float32),
        "actions": np.asarray(t["actions"], dtype=np.float32),
    }


async def main():
    args = main_args()
    rows = load(args.parquet)
    n = len(rows["actions"])
    report = {"requests": 0, "rows": n, "image_equal": 0, "wrist_equal": 0, "state_equal": 0,
              "first_mismatch": None}
    packer = msgpack_numpy.Packer()

    def check(k, obs):
        for key, col, count in (("observation/image", "image", "image_equal"),
                                ("observation/wrist_image", "wrist_image", "wrist_equal")):
            got = np.asarray(obs[key])
            if got.shape == rows[col][k].shape and np.array_equal(got, rows[col][k]):
                report[count] += 1
            elif report["first_mismatch"] is None:
                report["first_mismatch"] = f"request {k}: {key} {got.shape} differs from row {k}"
        state = np.asarray(obs["observation/state"], dtype=np.float32)
        if state.tobytes() == rows["state"][k].tobytes():
            report["state_equal"] += 1
        elif report["first_mismatch"] is None:
            report["first_mismatch"] = f"request {k}: state {state} vs {rows['state'][k]}"

    async def handler(ws):
        await ws.send(packer.pack({"policy": "demos-replay", "rows": n}))
        while True:
            try:
                obs = msgpack_numpy.unpackb(await ws.recv())
            except websockets.ConnectionClosed:
                break
            k = report["requests"]
            report["requests"] += 1
            if k < n:
                check(k, obs)
                action = rows["actions"][k]
            else:
                action = np.zeros(7, dtype=np.float32)
            with open(args.report, "w") as f:
                json.dump(report, f)
            await ws.send(packer.pack({"actions": action[None, :].astype(np.float32)}))

    async with websockets.asyncio.server.serve(handler, args.host, args.port, compression=None,
                                               max_size=None) as server:
        port = server.sockets[0].getsockname()[1]
        print(f"serving demos-replay on ws://{args.host}:{port}", flush=True)
        await server.serve_forever()


if __name__ == "__main__":
    asyncio.run(main())
