"""Dashboard benchmark: the 1 kHz loop in its own process beside the viser dashboard and its clients.

Run: ``python benchmarks/bench_dashboard.py [--seconds 30] [--browser] [--quiet-wait S]``.

Each scenario builds what ``exoffc serve`` builds, in this process: a ``ProcessClient`` (the loop
at 1 kHz in a spawned process, SCHED_FIFO 50 when allowed, default gains) and a ``Dashboard`` on
127.0.0.1 and a free port. This process is then the GUI process. The clients run in a separate
process (this script with ``--_client``), so their own CPU is not charged to the GUI process.

- ``0 clients``: the dashboard with nobody connected (the frame thread draws nothing, only reads the status).
- ``2 ws clients``: two non-rendering websocket clients (``websockets``). Each one opens the
  socket with the browser's subprotocol ``viser-v<version>`` and sends one
  ``ViewerCameraMessage``, as the browser does; viser registers a client only after that first
  camera message, and then the dashboard builds that client's panels and plots. The clients
  receive every message, decode it (zstd + msgpack) to count the message types, and render
  nothing.
- ``1 Chromium`` (``--browser``): one real headless Chromium (Playwright, Debian
  ``/usr/bin/chromium``, software WebGL) with the dashboard page open. Reported separately.

After the clients are registered and a warm-up of ``WARMUP_S``, the measurement window lasts
``--seconds``. Over the window it reports:

- the loop's period error (telemetry columns ``period_error``, ``overruns``, ``compute``, every
  tick, read from the shared-memory ring once a second): p50 / p99 / p99.9 / max, the ticks later
  than 5 ms, and the wall time spent computing each tick;
- the frames the browser drew per second (three.js's frame counter in the page, with ``--browser``);
- the GUI's achieved frame rate (``Dashboard.frames`` over the window) and, by wrapping
  ``Dashboard.frame`` on the instance, the frame's own wall time and CPU time, and the gap
  between frame starts;
- bytes per second received by each client: websocket payload counted by the client, and the
  TCP bytes the kernel sent on that connection (``ss -ti`` ``bytes_sent`` deltas, which include
  websocket framing);
- CPU % of one core (``/proc/<pid>/stat`` utime + stime deltas) of the GUI process and its
  main threads, the loop process and its loop thread, the clients' process, the Chromium
  processes, and of the busiest other processes on the machine (not this benchmark's), since
  they share the cores.

The cores are shared: the report also gives the whole machine's CPU use and the run-queue wait of
the frame and loop threads (``/proc/.../schedstat``), and warns when other processes were busy.
``--quiet-wait S`` waits up to S s before each scenario for the machine to be idle. Figures are
reported, never asserted.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.metadata
import json
import os
import platform
import re
import subprocess
import sys
import threading
import time

import numpy as np

CLK_TCK = os.sysconf("SC_CLK_TCK")
WARMUP_S = 3.0
LATE_S = 0.005
READ_EVERY_S = 1.0
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip

# The camera the dashboard asks for (exoffc_app.server CAMERA_*): at (0.15, -2.6, -0.45) looking along +y,
# up +z. In viser's OpenCV convention (+z forward, −y up) that is R = [[1,0,0],[0,0,1],[0,−1,0]],
# a −90° turn about x.
CAMERA_MESSAGE = {
    "type": "ViewerCameraMessage",
    "wxyz": [0.7071067811865476, -0.7071067811865476, 0.0, 0.0],
    "position": [0.15, -2.6, -0.45],
    "image_height": 800,
    "image_width": 1280,
    "fov": 0.8726646259971648,
    "near": 0.01,
    "far": 1000.0,
    "look_at": [0.15, 0.0, -0.45],
    "up_direction": [0.0, 0.0, 1.0],
}


# -- /proc ----------------------------------------------------------------------------------------


def _stat(path: str) -> tuple[int, float] | None:
    """(ppid, utime + stime [s]) from a /proc/<pid>/stat or /proc/<pid>/task/<tid>/stat file."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "; comm may hold spaces
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / CLK_TCK


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def processes() -> dict[int, tuple[int, float]]:
    """pid → (ppid, CPU time [s]) of every process on the machine."""
    out = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            s = _stat(f"/proc/{name}/stat")
            if s is not None:
                out[int(name)] = s
    return out


def thread_cpus(pid: int) -> dict[int, float]:
    """tid → CPU time [s] of every thread of ``pid``."""
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        s = _stat(f"/proc/{pid}/task/{tid}/stat")
        if s is not None:
            out[int(tid)] = s[1]
    return out


def schedstat(pid: int, tid: int) -> tuple[float, float]:
    """(time on a CPU, time waiting on a run queue) [s] of one thread (/proc/<pid>/task/<tid>/schedstat)."""
    try:
        with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
            run, wait, _ = f.read().split()
        return int(run) / 1e9, int(wait) / 1e9
    except (OSError, ValueError):
        return np.nan, np.nan


def machine_cpu() -> tuple[float, float]:
    """(busy, steal) CPU time [s] of the whole machine, all cores (/proc/stat)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return (sum(v[:8]) - v[3] - v[4] - v[7]) / CLK_TCK, v[7] / CLK_TCK


def wait_quiet(limit_s: float, busy_pct: float = 25.0, probe_s: float = 2.0) -> str:
    """Wait up to ``limit_s`` for the machine to be quiet (all cores busy < ``busy_pct`` % of one core)."""
    if limit_s <= 0:
        return ""
    deadline = time.monotonic() + limit_s
    while True:
        b0 = machine_cpu()[0]
        time.sleep(probe_s)
        busy = 100.0 * (machine_cpu()[0] - b0) / probe_s
        if busy < busy_pct:
            return f"machine quiet before the start ({busy:.0f} % of a core busy)"
        if time.monotonic() > deadline:
            return f"machine NOT quiet after waiting {limit_s:g} s ({busy:.0f} % of a core busy): started anyway"


def descendants(procs: dict[int, tuple[int, float]], root: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in procs.items():
        children.setdefault(ppid, []).append(pid)
    out, todo = set(), [root]
    while todo:
        pid = todo.pop()
        if pid in procs and pid not in out:
            out.add(pid)
            todo.extend(children.get(pid, ()))
    return out


def cpu_delta(p0: dict, p1: dict, pids) -> float:
    """CPU seconds used by ``pids`` between the snapshots (a process born in between counts whole)."""
    return sum(p1[p][1] - (p0[p][1] if p in p0 else 0.0) for p in pids if p in p1)


def tcp_bytes_sent(port: int) -> dict[int, int]:
    """Peer port → bytes the kernel sent on each established TCP connection from local ``port``."""
    try:
        text = subprocess.run(["ss", "-tinH", f"( sport = :{port} )"], capture_output=True, text=True,
                              timeout=5).stdout  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return {}
    out, peer = {}, None
    for line in text.splitlines():
        if not line.startswith(("\t", " ")):  # a socket's line; its details follow on an indented one
            addr = re.findall(r"\S+:(\d+)\s+\S+:(\d+)", line)
            peer = int(addr[0][1]) if addr and line.startswith("ESTAB") else None
        m = re.search(r"bytes_sent:(\d+)", line)
        if m and peer is not None:
            out[peer] = int(m.group(1))
    return out


# -- the clients (run in their own process: this script with --_client) -----------------------------


class Record:
    """What one client received: per websocket message, (monotonic time, bytes, {type: count})."""

    def __init__(self) -> None:
        self.rows: list = []
        self.connected = None

    def add(self, nbytes: int, types: dict | None = None) -> None:
        self.rows.append((time.monotonic(), nbytes, types or {}))


def _decode_types(data: bytes, zstd) -> dict[str, int]:
    """Message types in one viser frame: [8 B raw size][8 B zstd size][zstd msgpack][binary buffers]."""
    import msgspec

    size = int.from_bytes(data[0:8], "little")
    csize = int.from_bytes(data[8:16], "little")
    inner = msgspec.msgpack.decode(zstd.decompress(data[16 : 16 + csize], max_output_size=size))
    lengths = inner.get("binaryBufferLengths") or ()
    types: dict[str, list[int]] = {}
    for m in inner.get("messages", ()):
        key = m.get("type", "?").removesuffix("Message")
        if isinstance(m.get("updates"), dict):  # which node / props: where the bytes go
            key += f"({m['name'] + ' ' if m.get('name') else ''}{','.join(sorted(m['updates']))})"
        t = types.setdefault(key, [0, 0])
        t[0] += 1
        t[1] += len(msgspec.msgpack.encode(m)) + _binary_bytes(m, lengths)
    return types


def _binary_bytes(obj, lengths) -> int:
    """Bytes of the raw binary buffers a message refers to (its numpy arrays)."""
    if isinstance(obj, dict):
        if "__binary_index" in obj and "dtype" in obj:
            return lengths[obj["__binary_index"]]
        return sum(_binary_bytes(v, lengths) for v in obj.values())
    if isinstance(obj, list):
        return sum(_binary_bytes(v, lengths) for v in obj)
    return 0


def run_ws_clients(port: int, n: int) -> None:
    import msgspec
    import websockets.asyncio.client
    import zstandard

    version = importlib.metadata.version("viser")
    records = [Record() for _ in range(n)]

    async def one(rec: Record, stop: asyncio.Event) -> None:
        zstd = zstandard.ZstdDecompressor()
        async with websockets.asyncio.client.connect(
            f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{version}"], max_size=None, compression=None,
            open_timeout=30,
        ) as ws:  # fmt: skip
            rec.connected = time.monotonic()
            rec.local_port = ws.local_address[1]
            await ws.send(msgspec.msgpack.encode(CAMERA_MESSAGE))
            recv = asyncio.ensure_future(ws.recv())
            halt = asyncio.ensure_future(stop.wait())
            while True:
                done, _ = await asyncio.wait({recv, halt}, return_when=asyncio.FIRST_COMPLETED)
                if halt in done:
                    recv.cancel()
                    return
                data = recv.result()
                rec.add(len(data), _decode_types(data, zstd) if isinstance(data, bytes) else None)
                recv = asyncio.ensure_future(ws.recv())

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        on_stop = lambda: (sys.stdin.readline(), loop.call_soon_threadsafe(stop.set))  # noqa: E731
        threading.Thread(target=on_stop, daemon=True).start()
        await asyncio.gather(*(one(r, stop) for r in records))

    asyncio.run(main())
    print(json.dumps([{"connected": r.connected, "local_port": getattr(r, "local_port", None), "rows": r.rows}
                      for r in records]), flush=True)  # fmt: skip


def run_browser_client(port: int) -> None:
    from playwright.sync_api import sync_playwright

    rec = Record()
    stop = threading.Event()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        page = browser.new_context(viewport={"width": 1280, "height": 800}).new_page()

        def on_ws(ws) -> None:
            rec.connected = time.monotonic()
            ws.on("framereceived", lambda payload: rec.add(len(payload)))

        page.on("websocket", on_ws)
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=60_000)
        page.get_by_role("button", name="STOP").wait_for(state="visible", timeout=60_000)  # the client's panel
        print("ready", flush=True)
        threading.Thread(target=lambda: (sys.stdin.readline(), stop.set()), daemon=True).start()
        # What the page drew: three.js's frame counter, sampled about once a second (the page answers
        # between frames, so a sample can come late while it renders in software).
        rendered: list[tuple[float, int]] = []
        probe = "() => window.__viserTestpoints?.rendererInfo?.render?.frame ?? -1"
        while not stop.is_set():
            page.wait_for_timeout(100)  # lets Playwright deliver the frame events
            if not rendered or time.monotonic() - rendered[-1][0] >= 1.0:
                rendered.append((time.monotonic(), int(page.evaluate(probe))))
        browser.close()
    print(json.dumps([{"connected": rec.connected, "local_port": None, "rows": rec.rows, "rendered": rendered}]),
          flush=True)  # fmt: skip


# -- the GUI side (this process) ------------------------------------------------------------------


class FrameTimer:
    """Wraps ``Dashboard.frame`` on the instance: per frame, start time, frame index, wall and CPU time."""

    def __init__(self, dashboard) -> None:
        self.rows: list[tuple[float, int, float, float]] = []
        inner = dashboard.frame

        def timed() -> None:
            k = dashboard.frames
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                inner()
            finally:
                if dashboard.frames > k:  # frame() returns early (no count) before the first telemetry
                    self.rows.append((t0, k, time.perf_counter() - t0, time.thread_time() - c0))

        dashboard.frame = timed  # the frame thread looks the method up on every frame


def _realtime(pid: int) -> str:
    policies = set()
    for tid in thread_cpus(pid):
        try:
            policies.add(os.sched_getscheduler(tid))
        except OSError:
            pass
    return "SCHED_FIFO granted" if os.SCHED_FIFO in policies else "normal priority (SCHED_FIFO refused)"


def scenario(title: str, kind: str, n: int, seconds: float, quiet_wait: float = 0.0) -> dict:
    from exoffc_app.server import Dashboard
    from exoffc_core.control.gains import FieldGains
    from exoffc_core.runtime.process import LoopConfig, ProcessClient
    from exoffc_core.runtime.telemetry import column

    quiet = wait_quiet(quiet_wait)
    print(f"-- {title}: starting{'; ' + quiet if quiet else ''}", flush=True)
    me = os.getpid()
    client = ProcessClient(LoopConfig(gains=FieldGains.named("default")))
    dash = Dashboard(client, host="127.0.0.1", port=0)
    timer = FrameTimer(dash)
    port, loop_pid = dash.port, client.process.pid
    clients = None
    try:
        if kind != "none":
            clients = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--_client", kind,
                                        "--_port", str(port), "--_n", str(n)],
                                       stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
            deadline = time.monotonic() + 90.0
            if kind == "browser":
                line = clients.stdout.readline()  # type: ignore[union-attr]
                if line.strip() != "ready":
                    raise RuntimeError(f"the browser did not load the dashboard (got {line!r})")
            while len(dash.browsers) < n:
                if time.monotonic() > deadline or clients.poll() is not None:
                    raise RuntimeError(f"only {len(dash.browsers)} of {n} clients registered with the dashboard")
                time.sleep(0.05)
        time.sleep(WARMUP_S)

        frame_tid = dash._thread.native_id  # private, but this is a benchmark
        viser_tid = dash.server._websock_server._server_thread.native_id  # the asyncio event loop thread
        loop_tid = max(thread_cpus(loop_pid).items(), key=lambda kv: kv[1])[0]  # the busiest: the loop thread
        q0 = schedstat(me, frame_tid), schedstat(loop_pid, loop_tid), machine_cpu(), schedstat(loop_pid, loop_pid)
        p0, g0, l0, s0 = processes(), thread_cpus(me), thread_cpus(loop_pid), tcp_bytes_sent(port)
        w0, f0, m0 = time.monotonic(), dash.frames, time.perf_counter()
        chunks, last_tick, dropped = [], -1.0, 0
        while True:
            rows = client.history(READ_EVERY_S * 3)
            new = rows[column(rows, "tick") > last_tick] if len(rows) else rows
            if len(new):
                if last_tick >= 0 and column(new, "tick")[0] != last_tick + 1:
                    dropped += int(column(new, "tick")[0] - last_tick - 1)
                if last_tick >= 0:  # the first read only sets where the window starts
                    chunks.append(new)
                last_tick = column(new, "tick")[-1]
            if time.monotonic() - w0 >= seconds:
                break
            time.sleep(min(READ_EVERY_S, max(0.0, seconds - (time.monotonic() - w0))))
        p1, g1, l1, s1 = processes(), thread_cpus(me), thread_cpus(loop_pid), tcp_bytes_sent(port)
        q1 = schedstat(me, frame_tid), schedstat(loop_pid, loop_tid), machine_cpu(), schedstat(loop_pid, loop_pid)
        cmd = {p: _cmdline(p) for p in p1}  # now: the browser's processes are gone by the time we report
        w1, f1, m1 = time.monotonic(), dash.frames, time.perf_counter()
        realtime = _realtime(loop_pid)
        received = []
        if clients is not None:
            out, _ = clients.communicate("stop\n", timeout=60)
            received = json.loads(out.strip().splitlines()[-1])
    finally:
        if clients is not None and clients.poll() is None:
            clients.kill()
        dash.close()
        client.close()
    wall = w1 - w0
    pct = lambda cpu: 100.0 * cpu / wall  # noqa: E731

    r: dict = {"title": title, "kind": kind, "n": n, "wall": wall, "realtime": realtime, "quiet": quiet}
    # loop
    ticks = np.concatenate(chunks) if chunks else np.empty((0, 0))
    err = column(ticks, "period_error")
    err = err[np.isfinite(err)] * 1e3
    ov = column(ticks, "overruns")
    r["ticks"], r["dropped"] = len(err), dropped
    r["err"] = dict(zip(("p50", "p99", "p999"), np.percentile(err, [50, 99, 99.9]))) | {"max": err.max()}
    r["late"] = int(np.count_nonzero(err > LATE_S * 1e3))
    comp = column(ticks, "compute") * 1e3
    r["compute"] = np.percentile(comp, [50, 99]).tolist() + [comp.max()]
    r["overruns"] = int(ov[-1] - ov[0])
    # frames
    fr = [row for row in timer.rows if m0 <= row[0] < m1]
    starts = np.array([row[0] for row in fr])
    ks = np.array([row[1] for row in fr])
    dt = np.array([row[2] for row in fr]) * 1e3
    ct = np.array([row[3] for row in fr]) * 1e3
    r["fps"] = (f1 - f0) / wall
    if len(fr) > 1:
        r["gap"] = np.percentile(np.diff(starts) * 1e3, [99]).tolist() + [np.diff(starts).max() * 1e3]
        r["frame"] = np.percentile(dt, [50, 99]).tolist() + [dt.max(), ct.mean()]
    else:  # no browser: the frame thread draws nothing
        r["gap"], r["frame"] = [np.nan, np.nan], [np.nan] * 4
    plot = dt[ks % 6 == 3]
    r["plot_frame"] = np.percentile(plot, [50, 99]).tolist() if len(plot) else [np.nan, np.nan]
    plain = dt[(ks % 3 != 0) & (ks % 6 != 3)]
    r["plain_frame"] = np.percentile(plain, [50, 99]).tolist() if len(plain) else [np.nan, np.nan]
    drawn = [x for c in received for x in c.get("rendered", []) if w0 <= x[0] < w1 and x[1] >= 0]
    r["rendered_fps"] = (drawn[-1][1] - drawn[0][1]) / (drawn[-1][0] - drawn[0][0]) if len(drawn) > 1 else None
    # bytes
    r["clients"] = []
    for c in received:
        rows = [x for x in c["rows"] if w0 <= x[0] < w1]
        types: dict[str, list[float]] = {}
        for x in rows:
            for t, (k, b) in x[2].items():
                acc = types.setdefault(t, [0.0, 0.0])
                acc[0], acc[1] = acc[0] + k, acc[1] + b
        first = sum(x[1] for x in c["rows"] if c["connected"] and x[0] < c["connected"] + 2.0)
        tcp = s1.get(c["local_port"], np.nan) - s0.get(c["local_port"], np.nan) if c["local_port"] else np.nan
        r["clients"].append({
            "Bps": sum(x[1] for x in rows) / wall, "mps": len(rows) / wall, "first2s": first, "tcp_Bps": tcp / wall,
            "types": {t: (k / wall, b / wall) for t, (k, b) in types.items()},
        })  # fmt: skip
    if kind == "browser":  # the websocket is the only long-lived connection the page keeps
        socks = [s1[p] - s0[p] for p in s1 if p in s0]
        if socks and r["clients"]:
            r["clients"][0]["tcp_Bps"] = max(socks) / wall
    # CPU
    r["cpu_gui"] = pct(cpu_delta(p0, p1, [me]))
    th = {t: g1[t] - g0[t] for t in g1 if t in g0}
    r["cpu_frame"] = pct(th.get(frame_tid, np.nan))
    r["cpu_viser"] = pct(th.get(viser_tid, np.nan))
    r["cpu_reader"] = pct(th.get(threading.main_thread().native_id, np.nan))
    r["cpu_gui_other"] = r["cpu_gui"] - r["cpu_frame"] - r["cpu_viser"] - r["cpu_reader"]
    r["cpu_loop"] = pct(cpu_delta(p0, p1, [loop_pid]))
    r["cpu_loop_thread"] = pct(l1.get(loop_tid, np.nan) - l0.get(loop_tid, np.nan))
    r["runq_frame"] = pct(q1[0][1] - q0[0][1])
    r["runq_loop"] = pct(q1[1][1] - q0[1][1])
    r["cpu_relay"], r["runq_relay"] = pct(q1[3][0] - q0[3][0]), pct(q1[3][1] - q0[3][1])
    r["machine_busy"], r["machine_steal"] = pct(q1[2][0] - q0[2][0]), pct(q1[2][1] - q0[2][1])
    ours = descendants(p1, me) | descendants(p0, me)
    if clients is not None:
        tree = descendants(p1, clients.pid) | descendants(p0, clients.pid)
        chrome = {p for p in tree if "chromium" in cmd.get(p, "").split(" ")[0]}
        r["cpu_clients"] = pct(cpu_delta(p0, p1, [clients.pid]))
        r["cpu_driver"] = pct(cpu_delta(p0, p1, [p for p in tree if p != clients.pid and p not in chrome]))
        r["cpu_chrome"] = pct(cpu_delta(p0, p1, chrome))
        by_type: dict[str, float] = {}
        for p in chrome:
            m = re.search(r"--type=(\S+)", cmd.get(p, ""))
            key = m.group(1) if m else "browser"
            by_type[key] = by_type.get(key, 0.0) + pct(cpu_delta(p0, p1, [p]))
        r["cpu_chrome_types"] = by_type
    others = sorted(((pct(cpu_delta(p0, p1, [p])), p) for p in p1 if p not in ours and p != os.getppid()),
                    reverse=True)  # fmt: skip
    r["cpu_others"] = sum(c for c, _ in others)
    r["others_top"] = [(c, p, cmd.get(p, "")[:70]) for c, p in others[:4] if c >= 5.0]
    print(f"   done: {r['fps']:.1f} frames/s, loop p99 {r['err']['p99']:+.3f} ms", flush=True)
    return r


# -- report ---------------------------------------------------------------------------------------


def _f(v, fmt: str = "{:.2f}") -> str:
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def table(results: list[dict]) -> None:
    cols = [r["title"] for r in results]
    width = max(18, *(len(c) + 2 for c in cols))
    rows: list[tuple[str, list[str]]] = []

    def row(label: str, values) -> None:
        rows.append((label, list(values)))

    row("loop period error p50 [ms]", (_f(r["err"]["p50"], "{:+.4f}") for r in results))
    row("loop period error p99 [ms]", (_f(r["err"]["p99"], "{:+.3f}") for r in results))
    row("loop period error p99.9 [ms]", (_f(r["err"]["p999"], "{:+.3f}") for r in results))
    row("loop period error max [ms]", (_f(r["err"]["max"], "{:+.2f}") for r in results))
    row("loop ticks later than 5 ms", (str(r["late"]) for r in results))
    row("loop overruns", (str(r["overruns"]) for r in results))
    row("loop tick compute p50/p99/max [ms]",
        (f"{r['compute'][0]:.2f}/{r['compute'][1]:.2f}/{r['compute'][2]:.1f}" for r in results))  # fmt: skip
    row("loop ticks measured (dropped)", (f"{r['ticks']} ({r['dropped']})" for r in results))
    row("GUI frames [Hz] (target 30)", (_f(r["fps"]) for r in results))
    row("frames the browser drew [Hz]", (_f(r.get("rendered_fps")) for r in results))
    row("frame start gap p99/max [ms]", (f"{_f(r['gap'][0], '{:.1f}')}/{_f(r['gap'][1], '{:.1f}')}" for r in results))
    row("frame() wall p50/p99/max [ms]",
        (f"{_f(r['frame'][0], '{:.1f}')}/{_f(r['frame'][1], '{:.1f}')}/{_f(r['frame'][2], '{:.0f}')}"
         for r in results))  # fmt: skip
    row("frame() CPU mean [ms]", (_f(r["frame"][3]) for r in results))
    row("  scene-only frames p50/p99",
        (f"{_f(r['plain_frame'][0], '{:.1f}')}/{_f(r['plain_frame'][1], '{:.1f}')}" for r in results))  # fmt: skip
    row("  plot frames (k%6==3) p50/p99",
        (f"{_f(r['plot_frame'][0], '{:.1f}')}/{_f(r['plot_frame'][1], '{:.1f}')}" for r in results))  # fmt: skip
    row("bytes/s per client (ws payload)",
        ("/".join(_f(c["Bps"], "{:.0f}") for c in r["clients"]) or "—" for r in results))  # fmt: skip
    row("bytes/s per client (TCP, ss)",
        ("/".join(_f(c["tcp_Bps"], "{:.0f}") for c in r["clients"]) or "—" for r in results))  # fmt: skip
    row("ws messages/s per client", ("/".join(_f(c["mps"], "{:.1f}") for c in r["clients"]) or "—" for r in results))
    row("bytes in first 2 s after connect",
        ("/".join(f"{c['first2s']:.0f}" for c in r["clients"]) or "—" for r in results))  # fmt: skip
    row("CPU % GUI process (this one)", (_f(r["cpu_gui"], "{:.1f}") for r in results))
    row("  frame thread", (_f(r["cpu_frame"], "{:.1f}") for r in results))
    row("  viser event-loop thread", (_f(r["cpu_viser"], "{:.1f}") for r in results))
    row("  other threads (callbacks...)", (_f(r["cpu_gui_other"], "{:.1f}") for r in results))
    row("  benchmark reader (main)", (_f(r["cpu_reader"], "{:.1f}") for r in results))
    row("frame thread waiting for a CPU %", (_f(r["runq_frame"], "{:.1f}") for r in results))
    row("CPU % loop process", (_f(r["cpu_loop"], "{:.1f}") for r in results))
    row("  loop thread", (_f(r["cpu_loop_thread"], "{:.1f}") for r in results))
    row("loop thread waiting for a CPU %", (_f(r["runq_loop"], "{:.1f}") for r in results))
    row("  relay (main) thread CPU / waiting %",
        (f"{_f(r['cpu_relay'], '{:.1f}')} / {_f(r['runq_relay'], '{:.1f}')}" for r in results))  # fmt: skip
    row("CPU % client process (bench)", (_f(r.get("cpu_clients"), "{:.1f}") for r in results))
    row("CPU % Playwright driver (node)", (_f(r.get("cpu_driver") if r["kind"] == "browser" else None, "{:.1f}")
                                          for r in results))  # fmt: skip
    row("CPU % Chromium, all processes", (_f(r.get("cpu_chrome") if r["kind"] == "browser" else None, "{:.1f}")
                                         for r in results))  # fmt: skip
    row("CPU % other processes (not ours)", (_f(r["cpu_others"], "{:.1f}") for r in results))
    row(f"CPU % machine, all {os.cpu_count()} cores", (_f(r["machine_busy"], "{:.1f}") for r in results))
    lw = max(len(label) for label, _ in rows) + 2
    print("\n" + " " * lw + "".join(c.rjust(width) for c in cols))
    for label, values in rows:
        print(label.ljust(lw) + "".join(v.rjust(width) for v in values))
    for r in results:
        notes = [f"loop: {r['realtime']}, window {r['wall']:.1f} s" + (f"; {r['quiet']}" if r["quiet"] else "")]
        if r.get("cpu_chrome_types"):
            by_type = sorted(r["cpu_chrome_types"].items(), key=lambda kv: -kv[1])
            notes.append("Chromium CPU % by process type: " + ", ".join(f"{k} {v:.1f}" for k, v in by_type))
        if r["clients"] and r["clients"][0]["types"]:
            top = sorted(r["clients"][0]["types"].items(), key=lambda kv: -kv[1][1])[:8]
            notes.append(
                "client 0 by message type, per s (count, kB before zstd): "
                + ", ".join(f"{t} {k:.0f} {b / 1e3:.1f}" for t, (k, b) in top)
            )
        if r["cpu_others"] > 20.0:
            notes.append(
                f"WARNING: processes not of this benchmark used {r['cpu_others']:.0f} % of a core "
                f"({r['cpu_others'] / (os.cpu_count() or 1) / 100:.0%} of the machine) in this window"
            )
        if r["others_top"]:
            busy = "; ".join(f"{c:.0f} % pid {p} {cmd}" for c, p, cmd in r["others_top"])
            notes.append("busy other processes: " + busy)
        print(f"\n[{r['title']}] " + "\n    ".join(notes))


def main(seconds: float, browser: bool, quiet_wait: float = 0.0) -> None:
    load = os.getloadavg()
    print(f"machine: {platform.platform()}, Python {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; viser {importlib.metadata.version('viser')}; "
          f"CPU % is of one core, from /proc stat utime+stime")  # fmt: skip
    print(
        f"each scenario: fresh loop process + Dashboard, clients registered, {WARMUP_S:g} s warm-up, "
        f"{seconds:g} s measured"
    )
    results = [scenario("0 clients", "none", 0, seconds, quiet_wait),
               scenario("2 ws clients", "ws", 2, seconds, quiet_wait)]  # fmt: skip
    if browser:
        results.append(scenario("1 Chromium", "browser", 1, seconds, quiet_wait))
    table(results)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="measured window of each scenario [s] (default 30)")
    parser.add_argument("--browser", action="store_true", help="also run with one headless Chromium (Playwright)")
    parser.add_argument(
        "--quiet-wait",
        type=float,
        default=0.0,
        metavar="S",
        help="before each scenario wait up to S s for the machine to be idle (default 0: no wait)",
    )
    parser.add_argument("--_client", choices=("ws", "browser"), help=argparse.SUPPRESS)
    parser.add_argument("--_port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--_n", type=int, default=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._client == "ws":
        run_ws_clients(args._port, args._n)
    elif args._client == "browser":
        run_browser_client(args._port)
    else:
        if args.seconds <= 0:
            sys.exit("--seconds must be > 0")
        sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        main(args.seconds, args.browser, args.quiet_wait)
