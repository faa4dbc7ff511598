#!/usr/bin/env python3
"""Drives the same episodes with openpi's own client directly against a policy server and
through `safecast monitor`, and prints everything that came back as JSON. Used by
tests/monitor.rs.

    python tests/openpi_monitor_check.py DIRECT_URL MONITOR_URL STRIP_URL SPEC_JSON

SPEC_JSON: {"x0": [start x of each episode], "steps": inferences per episode,
            "same_connection": how many leading episodes share one connection}.
The first `same_connection` episodes go through one EpisodeNumberingPolicy connection
(reset() between episodes: the "safecast/episode" key); the others each open a new
WebsocketClientPolicy connection (a new connection is a new episode).
"""

import json
import os
import sys

import numpy as np
from openpi_client import websocket_client_policy

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "examples"))
from monitored_policy import EpisodeNumberingPolicy  # noqa: E402

GRAY = np.full((16, 16, 3), 128, dtype=np.uint8)


def obs(state: np.ndarray) -> dict:
    return {
        "observation/image": GRAY,
        "observation/wrist_image": GRAY,
        "observation/state": state,
        "prompt": "pick up the black bowl",
    }


def plain(v):
    if isinstance(v, np.ndarray):
        return {"dtype": str(v.dtype), "shape": list(v.shape), "values": v.astype(np.float64).ravel().tolist()}
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return v


def main(direct_url: str, monitor_url: str, strip_url: str, spec: dict) -> None:
    direct = websocket_client_policy.WebsocketClientPolicy(direct_url)
    shared = EpisodeNumberingPolicy(monitor_url)
    result = {"metadata": shared.get_server_metadata(), "episodes": []}
    for e, x0 in enumerate(spec["x0"]):
        if e < spec["same_connection"]:
            mon = shared
            if e > 0:
                mon.reset()
        else:
            mon = websocket_client_policy.WebsocketClientPolicy(monitor_url)
        state = np.array([x0, 0.05, 1.15, 3.1, 0.0, 0.0, 0.04, -0.04], dtype=np.float64)
        replies = []
        for _ in range(spec["steps"]):
            o = obs(state.copy())
            d = direct.infer(o)
            m = mon.infer(o)
            replies.append(
                {
                    "state": state.tolist(),
                    "direct_actions": plain(d["actions"]),
                    "monitor_actions": plain(m["actions"]),
                    "direct_keys": sorted(d.keys()),
                    "keys": sorted(m.keys()),
                    "hidden": plain(m["hidden_state"]),
                    "safecast": {k: plain(v) for k, v in m.items() if k.startswith("safecast/")},
                }
            )
            state = state + np.concatenate([0.05 * np.asarray(d["actions"][0][:3], dtype=np.float64), np.zeros(5)])
        result["episodes"].append({"x0": x0, "replies": replies})
    stripped = websocket_client_policy.WebsocketClientPolicy(strip_url)
    s = stripped.infer(obs(np.array([-0.3, 0.05, 1.15, 3.1, 0.0, 0.0, 0.04, -0.04])))
    result["stripped_keys"] = sorted(s.keys())
    result["stripped_metadata"] = stripped.get_server_metadata()
    print(json.dumps(result))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4]))
