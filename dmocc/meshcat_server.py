"""A meshcat server whose web side listens on loopback only.

The stock ``meshcat-server`` serves HTTP and the websocket on all interfaces; this
wrapper binds them to 127.0.0.1 (its ZeroMQ side is on 127.0.0.1 already).
``start()`` runs it as a subprocess and returns ``(process, zmq_url, web_url)``.
"""

from __future__ import annotations

import subprocess
import sys
import threading


def start() -> tuple[subprocess.Popen, str, str]:
    """Start the loopback server; the caller kills the process when done."""
    proc = subprocess.Popen([sys.executable, "-u", "-m", "dmocc.meshcat_server"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, start_new_session=True, text=True)
    urls = {}
    while len(urls) < 2:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the meshcat server exited with code {proc.wait()} before printing its URLs")
        key, _, value = line.strip().partition("=")
        if key in ("zmq_url", "web_url"):
            urls[key] = value
    threading.Thread(target=lambda: proc.stdout.read(), daemon=True).start()  # keep its pipe drained
    return proc, urls["zmq_url"], urls["web_url"]


def main() -> None:
    import tornado.web

    listen = tornado.web.Application.listen

    def loopback(self, port, address="127.0.0.1", **kwargs):
        return listen(self, port, address="127.0.0.1", **kwargs)

    tornado.web.Application.listen = loopback
    from meshcat.servers.zmqserver import main as serve

    serve()


if __name__ == "__main__":
    main()
