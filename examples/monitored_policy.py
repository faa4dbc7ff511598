"""Episode numbering for openpi-client behind `safecast monitor`.

openpi-client's ``WebsocketClientPolicy.reset()`` sends nothing over the wire (openpi-client
0.1.2: ``def reset(self): pass``), and openpi's LIBERO example keeps one connection for all its
episodes, so a proxy cannot tell where one episode ends and the next begins. The safecast monitor
starts a new episode on every new connection, and whenever the observation key
``"safecast/episode"`` changes value (it removes the key before forwarding, so the policy server
never sees it). This wrapper sets that key: ``reset()`` starts a new episode, exactly where
openpi's ``Runtime`` and ``ActionChunkBroker`` already call it.

    from monitored_policy import EpisodeNumberingPolicy
    policy = EpisodeNumberingPolicy("ws://127.0.0.1:8001")   # the monitor, not the server
    ...
    policy.reset()                 # at the start of each episode
    out = policy.infer(obs)        # out["safecast/alarm"], out["safecast/score"], ...
"""

from __future__ import annotations

from typing import Dict

from openpi_client import websocket_client_policy

EPISODE_KEY = "safecast/episode"


class EpisodeNumberingPolicy(websocket_client_policy.WebsocketClientPolicy):
    """A ``WebsocketClientPolicy`` whose ``reset()`` marks an episode boundary for the monitor."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._episode = 0

    def reset(self) -> None:
        super().reset()
        self._episode += 1

    def infer(self, obs: Dict) -> Dict:  # noqa: UP006
        return super().infer({**obs, EPISODE_KEY: self._episode})
