"""Lab workers on other hosts: they register with the front and the front relays to them.

On a second machine (same motionlab version, same secret)::

    MOTIONLAB_CLUSTER_TOKEN=s3cret motionlab lab-worker --host 0.0.0.0 --port 8101 \\
        --control-port 8102 --advertise lab2.example.org --register http://front.example.org:8000

and the front runs ``MOTIONLAB_CLUSTER_TOKEN=s3cret motionlab serve --workers N``. The worker
sends a heartbeat (``POST /cluster/register`` with its websocket and control addresses) every
few seconds; the front adds it to its pool on the first one, polls its ``/status`` like a local
worker's and places students on it. A remote worker that stops answering for
``REMOTE_TIMEOUT`` seconds is dropped (the front cannot restart it); its students reconnect to
another worker in their last configuration. Only the front needs to be reachable by browsers:
the workers need to be reachable by the front (the websocket and the control port), and the
secret keeps other processes from joining or steering them. Use a private network or a
firewall between the hosts: the relay's hop to the worker is plain ``ws://``.
"""

from __future__ import annotations

import json
import sys
import threading
import urllib.error
import urllib.request

TOKEN_HEADER = "X-Motionlab-Token"
HEARTBEAT_SECONDS = 2.0
REMOTE_TIMEOUT = 10.0  # s without a status or a heartbeat: the remote worker is dropped


class Heartbeat:
    """The worker side: announce this worker to the front every ``interval`` seconds."""

    def __init__(
        self,
        front: str,
        token: str,
        name: str,
        lab_url: str,
        control_url: str,
        interval: float = HEARTBEAT_SECONDS,
    ) -> None:
        self.url = front.rstrip("/") + "/cluster/register"
        self.token = token
        self.body = json.dumps(
            {"name": name, "lab_url": lab_url, "control_url": control_url}
        ).encode()
        self.interval = interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lab-worker-heartbeat", daemon=True)
        self.accepted = threading.Event()
        self.last_error = ""

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def beat(self) -> bool:
        req = urllib.request.Request(
            self.url,
            data=self.body,
            method="POST",
            headers={"Content-Type": "application/json", TOKEN_HEADER: self.token},
        )
        try:
            with urllib.request.urlopen(req, timeout=5) as r:
                r.read()
            self.accepted.set()
            self.last_error = ""
            return True
        except urllib.error.HTTPError as ex:
            err = f"{ex.code} {ex.read().decode(errors='replace')[:200]}"
        except OSError as ex:
            err = str(ex)
        if err != self.last_error:  # say it once, not every beat
            print(f"motionlab lab-worker: the front at {self.url} refused: {err}", file=sys.stderr)
            self.last_error = err
        return False

    def _run(self) -> None:
        while not self._stop.is_set():
            self.beat()
            self._stop.wait(self.interval)
