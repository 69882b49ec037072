"""Health check of a running ``exoffc serve``: ``python -m exoffc_app.healthcheck --port 8080``.

Exit 0 when ``GET http://HOST:PORT/`` answers 200 within the timeout (3 s), else exit 1 with a
one-line reason on stderr. Standard library only (the container image has no curl), and no
proxy: the check always talks to the server directly, whatever ``http_proxy`` says. Beyond the
package's ``__init__`` it imports nothing of the dashboard, so it is cheap to run every few seconds.
"""

from __future__ import annotations

import argparse
import http.client
import sys
import time
import urllib.error
import urllib.request

DEFAULT_HOST = "127.0.0.1"
DEFAULT_TIMEOUT_S = 3.0


def url_for(host: str, port: int) -> str:
    """``http://host:port/``, with an IPv6 literal in brackets."""
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"http://{host}:{port}/"


def check(host: str = DEFAULT_HOST, port: int = 8080, timeout: float = DEFAULT_TIMEOUT_S) -> tuple[bool, str]:
    """(healthy, message): healthy when ``GET /`` answers 200 within ``timeout`` seconds."""
    url = url_for(host, port)
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    start = time.monotonic()
    try:
        with opener.open(urllib.request.Request(url, method="GET"), timeout=timeout) as response:
            status = response.status
            response.read(1)
    except urllib.error.HTTPError as exc:
        return False, f"{url} answered HTTP {exc.code}"
    except (urllib.error.URLError, OSError, http.client.HTTPException) as exc:
        reason = exc.reason if isinstance(exc, urllib.error.URLError) else exc
        if isinstance(reason, TimeoutError):
            return False, f"{url} did not answer within {timeout:g} s"
        return False, f"{url} unreachable: {reason}"
    elapsed = time.monotonic() - start
    if elapsed > timeout:
        return False, f"{url} answered after {elapsed:.1f} s (limit {timeout:g} s)"
    if status != 200:
        return False, f"{url} answered HTTP {status}"
    return True, f"{url} answered 200 in {elapsed * 1000:.0f} ms"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m exoffc_app.healthcheck", description=__doc__.splitlines()[0])
    p.add_argument("--host", default=DEFAULT_HOST, help=f"server address (default {DEFAULT_HOST})")
    p.add_argument("--port", type=int, default=8080, help="server port (default 8080)")
    p.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        help=f"seconds to wait for the answer (default {DEFAULT_TIMEOUT_S:g})",
    )
    args = p.parse_args(argv)
    healthy, message = check(args.host, args.port, args.timeout)
    if healthy:
        print(f"healthy: {message}")
        return 0
    print(f"unhealthy: {message}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
