#!/usr/bin/env python3
"""Drives a policy server with openpi's own client (openpi_client.WebsocketClientPolicy), the
way openpi's LIBERO example does (float64 state, uint8 224x224 images), and prints what came back
as JSON. Used by tests/policy_interop.rs against `safecast serve`.

    python tests/openpi_client_check.py ws://127.0.0.1:8000
"""

import json
import sys

import numpy as np
from openpi_client import websocket_client_policy


def image(seed: int) -> np.ndarray:
    i = np.arange(224 * 224 * 3, dtype=np.int64)
    return ((i * 7 + seed) % 256).astype(np.uint8).reshape(224, 224, 3)


def main(url: str) -> None:
    client = websocket_client_policy.WebsocketClientPolicy(url)
    obs = {
        "observation/image": image(0),
        "observation/wrist_image": image(100),
        "observation/state": np.array([-0.25, 0.05, 1.15, 3.1, 0.0, 0.0, 0.04, -0.04], dtype=np.float64),
        "prompt": "pick up the black bowl",
    }
    out = client.infer(obs)
    result = {
        "metadata": client.get_server_metadata(),
        "actions": np.asarray(out["actions"]).tolist(),
        "actions_dtype": str(np.asarray(out["actions"]).dtype),
        "hidden": np.asarray(out["hidden_state"]).tolist(),
        "policy_timing": {k: float(v) for k, v in out.get("policy_timing", {}).items()},
    }
    # A request the server cannot handle: it answers with a text frame.
    try:
        client.infer({"prompt": "no state"})
        result["error"] = None
    except RuntimeError as e:
        result["error"] = str(e)
    print(json.dumps(result))


if __name__ == "__main__":
    main(sys.argv[1])
