#!/usr/bin/env python3
"""A small policy server in openpi's websocket protocol, for safecast.

    python examples/policy_server.py --port 8000
    safecast rollout --policy ws://127.0.0.1:8000 --out runs/

Protocol (the same as openpi's ``WebsocketPolicyServer``):
  * on connect the server sends one binary frame: msgpack(metadata);
  * each request is a binary frame msgpack(obs) with the LIBERO keys
    ``observation/image`` and ``observation/wrist_image`` (uint8 HxWx3, already rotated 180 deg
    and resized with padding to 224 by the client), ``observation/state`` (8 floats: eef pos,
    eef axis-angle, 2 finger qpos) and ``prompt``;
  * each reply is msgpack({"actions": float32 [H, 7], "policy_timing": {"infer_ms": ...},
    <hidden key>: float32 [D] or [K, D]}); arrays use openpi_client.msgpack_numpy, whose
    marker keys are msgpack bin;
  * on an error the server sends the traceback as a text frame and closes with code 1011;
  * ``GET /healthz`` answers 200.

``--rest`` serves OpenVLA's ``POST /act`` (json_numpy) instead, for ``--policy http://HOST:PORT/act``.

To serve a real VLA, replace ``StandInPolicy`` by a class with the same ``infer(obs) -> dict``
method (see ``VlaPolicy`` below for where the model call and the hidden-state extraction go).

The stand-in is the same math as safecast's in-process ``scripted-noise`` policy (see
src/policy/scripted.rs), so both servers give the same actions for the same observation.

Fault injection for tests: ``--fault KIND --after N`` answers N requests normally, then
  die-mid-episode  exits the process without answering,
  never-answer     keeps the connection open and never replies,
  garbage          sends bytes that are not msgpack,
  wrong-shape      sends actions of shape [H, 6],
  nan              sends a NaN in the actions,
  traceback        raises inside the policy (text frame + close 1011),
  nan-hidden       sends a NaN in the hidden state,
  hidden-dim-change  sends a hidden state one longer than before,
  huge-chunk       sends an action chunk of a million rows,
  pings            sends a ping every 0.2 s and never replies,
  trickle          sends the reply frame one byte every 0.2 s.
"""

from __future__ import annotations

import argparse
import asyncio
import http
import math
import os
import sys
import time
import traceback

import numpy as np
import websockets
import websockets.asyncio.server
import websockets.frames
from openpi_client import msgpack_numpy

MASK64 = (1 << 64) - 1

# Constants shared with src/policy/scripted.rs.
TARGET_M = (-0.05, 0.10, 1.00)
STEP_M = 0.05
GAIN = 0.5
POS_NOISE = 0.1
ROT_NOISE = 0.05
CLOSE_RADIUS_M = 0.03
W_SCALE = 0.5
W_SEED_XOR = 0x9E3779B97F4A7C15
FEATURES = 15


class SplitMix64:
    """SplitMix64, a few lines in any language (the Rust side uses the same)."""

    def __init__(self, seed: int):
        self.state = seed & MASK64

    def next_u64(self) -> int:
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK64
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        return z ^ (z >> 31)

    def next_signed(self) -> float:
        u = (self.next_u64() >> 11) * (1.0 / float(1 << 53))
        return 2.0 * u - 1.0


def fnv1a64(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & MASK64
    return h


def mean_rgb(img) -> list[float]:
    if img is None:
        return [0.0, 0.0, 0.0]
    arr = np.asarray(img, dtype=np.uint8).reshape(-1, 3)
    n = arr.shape[0]
    if n == 0:
        return [0.0, 0.0, 0.0]
    sums = arr.astype(np.uint64).sum(axis=0)
    return [float(int(s)) / n / 255.0 for s in sums]


class StandInPolicy:
    """Deterministic, observation-only stand-in for a VLA."""

    def __init__(self, seed: int = 0, hidden_dim: int = 64, horizon: int = 10):
        self.seed = seed
        self.hidden_dim = hidden_dim
        self.horizon = max(1, horizon)
        rng = SplitMix64(seed ^ W_SEED_XOR)
        self.weights = [W_SCALE * rng.next_signed() for _ in range(hidden_dim * FEATURES)]

    @property
    def metadata(self) -> dict:
        return {
            "policy": "scripted-noise",
            "seed": self.seed,
            "hidden_dim": self.hidden_dim,
            "horizon": self.horizon,
            "action_dim": 7,
            "server": "examples/policy_server.py",
        }

    def actions(self, state: np.ndarray, prompt: str) -> np.ndarray:
        key = state.astype("<f4").tobytes() + prompt.encode("utf-8")
        rng = SplitMix64(self.seed ^ fnv1a64(key))
        p = [float(state[0]), float(state[1]), float(state[2])]
        out = np.zeros((self.horizon, 7), dtype=np.float32)
        for h in range(self.horizon):
            dist2 = 0.0
            cmd = [0.0, 0.0, 0.0]
            for k in range(3):
                err = TARGET_M[k] - p[k]
                dist2 += err * err
                cmd[k] = min(max(err / STEP_M * GAIN, -1.0), 1.0)
            for k in range(3):
                out[h, k] = cmd[k] + POS_NOISE * rng.next_signed()
            for k in range(3, 6):
                out[h, k] = ROT_NOISE * rng.next_signed()
            out[h, 6] = -1.0 if math.sqrt(dist2) > CLOSE_RADIUS_M else 1.0
            for k in range(3):
                p[k] += STEP_M * cmd[k]
        return out

    def hidden(self, agentview, wrist, state: np.ndarray) -> np.ndarray:
        x = mean_rgb(agentview) + mean_rgb(wrist) + [float(v) for v in state] + [1.0]
        out = np.zeros(self.hidden_dim, dtype=np.float32)
        for d in range(self.hidden_dim):
            row = self.weights[d * FEATURES : (d + 1) * FEATURES]
            z = 0.0
            for w, v in zip(row, x):
                z += w * v
            out[d] = math.tanh(z)
        return out

    def infer(self, obs: dict) -> dict:
        state = np.asarray(obs["observation/state"], dtype=np.float32).reshape(8)
        prompt = str(obs.get("prompt", ""))
        return {
            "actions": self.actions(state, prompt),
            # Our extension: the hidden state under a configurable key.
            "hidden_state": self.hidden(obs.get("observation/image"), obs.get("observation/wrist_image"), state),
        }


class VlaPolicy:
    """Where a real VLA goes (sketch; not used by default).

    openpi (pi0 / pi0-FAST):
        from openpi.policies import policy_config
        self.policy = policy_config.create_trained_policy(train_config, checkpoint_dir)
        result = self.policy.infer(obs)            # {"actions": [H, 7], ...}
      Hidden state (SAFE uses the action expert before its output projection, mean-pooled,
      1024-d for pi0): register a forward hook on that module, keep its output, and put
      ``hidden.mean(axis=tokens)`` under the hidden key.

    OpenVLA: the last-layer hidden states at the 7 action tokens, mean-pooled (4096-d), from
      ``output_hidden_states=True`` in ``generate``.
    """

    def infer(self, obs: dict) -> dict:  # pragma: no cover - a template
        raise NotImplementedError("plug your model in here")


class Fault:
    def __init__(self, kind: str | None, after: int):
        self.kind = kind
        self.after = after
        self.count = 0

    def due(self) -> bool:
        self.count += 1
        return self.kind is not None and self.count > self.after


def raw_frame(payload: bytes) -> bytes:
    """An unmasked, final binary websocket frame (RFC 6455 section 5.2), as a server sends it."""
    n = len(payload)
    if n < 126:
        head = bytes([0x82, n])
    elif n < 1 << 16:
        head = bytes([0x82, 126]) + n.to_bytes(2, "big")
    else:
        head = bytes([0x82, 127]) + n.to_bytes(8, "big")
    return head + payload


def make_handler(policy, hidden_key: str, fault: Fault):
    packer = msgpack_numpy.Packer()

    async def handler(ws):
        await ws.send(packer.pack(policy.metadata))
        while True:
            try:
                raw = await ws.recv()
                t0 = time.monotonic()
                obs = msgpack_numpy.unpackb(raw)
                kind = fault.kind if fault.due() else None
                if kind == "die-mid-episode":
                    os._exit(3)
                if kind == "never-answer":
                    await asyncio.sleep(1e9)
                if kind == "garbage":
                    await ws.send(b"\xde\xad\xbe\xef" * 16)
                    continue
                if kind == "traceback":
                    raise RuntimeError("injected fault: the policy crashed")
                if kind == "pings":
                    while True:
                        await ws.ping()
                        await asyncio.sleep(0.2)
                result = dict(policy.infer(obs))
                if kind == "nan-hidden":
                    h = np.array(result["hidden_state"], dtype=np.float32)
                    h[3] = np.nan
                    result["hidden_state"] = h
                if kind == "hidden-dim-change":
                    h = np.asarray(result["hidden_state"], dtype=np.float32)
                    result["hidden_state"] = np.concatenate([h, np.zeros(1, dtype=np.float32)])
                if kind == "huge-chunk":
                    result["actions"] = np.zeros((1_000_000, 7), dtype=np.float32)
                if kind == "wrong-shape":
                    result["actions"] = np.asarray(result["actions"])[:, :6].copy()
                if kind == "nan":
                    a = np.array(result["actions"], dtype=np.float32)
                    a[0, 2] = np.nan
                    result["actions"] = a
                if "hidden_state" in result and hidden_key != "hidden_state":
                    result[hidden_key] = result.pop("hidden_state")
                infer_ms = (time.monotonic() - t0) * 1000.0
                result["policy_timing"] = {"infer_ms": infer_ms}
                result["server_timing"] = {"infer_ms": infer_ms}
                if kind == "trickle":
                    # One binary frame, written to the socket a byte at a time.
                    data = raw_frame(packer.pack(result))
                    for i in range(len(data)):
                        ws.transport.write(data[i : i + 1])
                        await asyncio.sleep(0.2)
                    continue
                await ws.send(packer.pack(result))
            except websockets.ConnectionClosed:
                break
            except Exception:
                await ws.send(traceback.format_exc())
                await ws.close(
                    code=websockets.frames.CloseCode.INTERNAL_ERROR,
                    reason="Internal server error. Traceback included in previous frame.",
                )
                raise

    return handler


def tls_context(cert: str | None, key: str | None):
    """A server TLS context for --tls-cert/--tls-key (PEM), or None for plain ws:// and http://."""
    if not cert:
        return None
    import ssl

    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.load_cert_chain(cert, key)
    return ctx


def serve_rest(policy, host: str, port: int, hidden_key: str, tls=None) -> None:
    """OpenVLA-style REST: POST /act with {"image": json_numpy, "instruction", "unnorm_key"};
    replies {"action": json_numpy float32 [7], <hidden key>: [D]}. OpenVLA sends no robot state,
    so the stand-in sees a zero state."""
    import base64
    import json
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    def decode(obj):
        if isinstance(obj, dict) and "__numpy__" in obj:
            return np.frombuffer(base64.b64decode(obj["__numpy__"]), dtype=np.dtype(obj["dtype"])).reshape(obj["shape"])
        return obj

    def encode(arr: np.ndarray) -> dict:
        arr = np.ascontiguousarray(arr)
        return {"__numpy__": base64.b64encode(arr.tobytes()).decode(), "dtype": arr.dtype.str, "shape": list(arr.shape)}

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def _reply(self, code: int, body: bytes, ctype: str = "application/json"):
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self):
            if self.path == "/healthz":
                self._reply(200, b"OK\n", "text/plain")
            else:
                self._reply(404, b"not found\n", "text/plain")

        def do_POST(self):
            if self.path != "/act":
                self._reply(404, b"not found\n", "text/plain")
                return
            try:
                payload = json.loads(self.rfile.read(int(self.headers.get("Content-Length", 0))))
                obs = {
                    "observation/image": decode(payload["image"]),
                    "observation/state": np.zeros(8, dtype=np.float32),
                    "prompt": payload["instruction"],
                }
                result = policy.infer(obs)
                body = {"action": encode(np.asarray(result["actions"][0], dtype=np.float32)),
                        hidden_key: [float(v) for v in result["hidden_state"]]}
                self._reply(200, json.dumps(body).encode())
            except Exception:
                self._reply(500, traceback.format_exc().encode(), "text/plain")

    server = ThreadingHTTPServer((host, port), Handler)
    scheme = "http"
    if tls is not None:
        server.socket = tls.wrap_socket(server.socket, server_side=True)
        scheme = "https"
    print(f"serving scripted-noise on {scheme}://{host}:{server.server_address[1]}/act (REST)", flush=True)
    server.serve_forever()


def health_check(connection, request):
    if request.path == "/healthz":
        return connection.respond(http.HTTPStatus.OK, "OK\n")
    return None


async def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000, help="0 picks a free port (printed on stdout)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hidden-dim", type=int, default=64)
    ap.add_argument("--horizon", type=int, default=10)
    ap.add_argument("--hidden-key", default="hidden_state")
    ap.add_argument(
        "--fault",
        choices=[
            "die-mid-episode",
            "never-answer",
            "garbage",
            "wrong-shape",
            "nan",
            "traceback",
            "nan-hidden",
            "hidden-dim-change",
            "huge-chunk",
            "pings",
            "trickle",
        ],
    )
    ap.add_argument("--after", type=int, default=0, help="requests answered normally before the fault")
    ap.add_argument("--rest", action="store_true", help="serve OpenVLA-style POST /act instead of websockets")
    ap.add_argument("--tls-cert", help="PEM certificate: serve wss:// (or https:// with --rest)")
    ap.add_argument("--tls-key", help="PEM private key of --tls-cert")
    args = ap.parse_args()
    tls = tls_context(args.tls_cert, args.tls_key)

    policy = StandInPolicy(args.seed, args.hidden_dim, args.horizon)
    if args.rest:
        await asyncio.to_thread(serve_rest, policy, args.host, args.port, args.hidden_key, tls)
        return
    handler = make_handler(policy, args.hidden_key, Fault(args.fault, args.after))
    async with websockets.asyncio.server.serve(
        handler,
        args.host,
        args.port,
        compression=None,
        max_size=None,
        process_request=health_check,
        ssl=tls,
    ) as server:
        port = server.sockets[0].getsockname()[1]
        scheme = "wss" if tls else "ws"
        print(f"serving scripted-noise on {scheme}://{args.host}:{port} (GET /healthz for liveness)", flush=True)
        await server.serve_forever()


if __name__ == "__main__":
    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        sys.exit(0)
