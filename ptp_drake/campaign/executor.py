"""Where a campaign's chunks run: this process, a LocalCluster, or an existing Dask scheduler, checked first.

* :func:`check_scheduler_address`: the address's form (``tcp://HOST:PORT`` or ``tls://HOST:PORT``), no network.
* :func:`connect`: first, within :data:`SCHEDULER_TIMEOUT_S` of the call and without importing Dask, a TCP
  connection and (tcp://) the first message a Dask server sends unasked, its handshake, read with a deadline and
  checked for the layout of a Dask message (an HTTP server sends nothing; another service sends bytes of
  another layout); then, within SCHEDULER_TIMEOUT_S of distributed's import, ``distributed.Client`` in a
  thread joined with the time left and at least one worker.
* :func:`local_client`: a LocalCluster whose worker processes ignore SIGINT (they are started while this
  process ignores and holds it, and a spawned interpreter keeps an ignored SIGINT), so Ctrl-C reaches the
  client alone; a Ctrl-C during the start is delivered when the workers are up.
* :func:`quiet_close`: client and cluster closed with SIGINT ignored and distributed's loggers silenced.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import struct
import threading
import time
from collections.abc import Iterator
from urllib.parse import urlsplit

from ..errors import ConfigError

#: Seconds within which a scheduler must accept a connection, hand-shake and show one worker (exit 2 if not).
SCHEDULER_TIMEOUT_S = 5.0
#: Address schemes of a Dask scheduler the campaign connects to.
SCHEMES = ("tcp", "tls")
#: Largest first frame accepted from a scheduler during the probe (its handshake is about 100 bytes).
MAX_HANDSHAKE_BYTES = 1 << 16
#: Seconds given to the client and a LocalCluster to close.
CLOSE_TIMEOUT_S = 10.0
_QUIET_LOGGERS = ("distributed", "tornado", "asyncio")


def available_cores() -> int:
    """Cores this process may run on (``os.sched_getaffinity``; ``os.cpu_count()`` where it does not exist)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def check_scheduler_address(address: object) -> tuple[str, str, int]:
    """(scheme, host, port) of ``tcp://HOST:PORT`` or ``tls://HOST:PORT``; ConfigError naming what is wrong."""
    if not isinstance(address, str) or "://" not in address:
        raise ConfigError(f"scheduler: expected an address like tcp://HOST:PORT, got {address!r}")
    parts = urlsplit(address)
    scheme = parts.scheme.lower()
    if scheme in ("http", "https"):
        raise ConfigError(
            f"scheduler: {address} is a web address (the dashboard's); the scheduler's is tcp://HOST:PORT "
            "(8786 by default)"
        )
    if scheme == "inproc":
        raise ConfigError(f"scheduler: {address}: inproc:// lives inside one process; give tcp:// or tls://")
    if scheme not in SCHEMES:
        raise ConfigError(f"scheduler: scheme {scheme}:// of {address} is not supported; give tcp:// or tls://")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None or not 1 <= port <= 65535 or parts.path not in ("", "/"):
        raise ConfigError(f"scheduler: expected {scheme}://HOST:PORT with PORT in [1, 65535], got {address!r}")
    return scheme, host, port


def _distributed():
    """The ``distributed`` module; ConfigError naming the extra when it is not installed."""
    try:
        import distributed
    except ImportError:
        raise ConfigError(
            "workers/scheduler: Dask is not installed: pip install 'ptp_drake[campaign]', or run in this "
            "process with --workers 0"
        ) from None
    return distributed


def _recv_exact(sock: socket.socket, n: int, deadline: float) -> bytes | None:
    """``n`` bytes from ``sock`` before ``deadline`` (monotonic), or None (timeout or closed)."""
    buf = b""
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        sock.settimeout(left)
        try:
            part = sock.recv(n - len(buf))
        except (TimeoutError, OSError):
            return None
        if not part:
            return None
        buf += part
    return buf


def _probe(address: str, scheme: str, host: str, port: int, deadline: float) -> None:
    """ConfigError unless ``host:port`` accepts a connection and (tcp) sends a Dask handshake before ``deadline``."""
    within = f"within {SCHEDULER_TIMEOUT_S:g} s"
    try:
        sock = socket.create_connection((host, port), timeout=max(0.01, deadline - time.monotonic()))
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ConfigError(f"scheduler: cannot reach the Dask scheduler at {address} {within} ({why})") from None
    with sock:
        if scheme != "tcp":
            return  # tls: the TLS handshake comes first; Client checks the rest
        head = _recv_exact(sock, 8, deadline)
        if head is None:
            raise ConfigError(
                f"scheduler: {address} accepted a connection but sent no Dask handshake {within}: it is not a "
                "Dask scheduler (an HTTP server waits for a request)"
            )
        (n,) = struct.unpack("Q", head)
        body = _recv_exact(sock, n, deadline) if 0 < n <= MAX_HANDSHAKE_BYTES else None
        if body is None or not _is_handshake(body):
            raise ConfigError(
                f"scheduler: {address} is not a Dask scheduler: its first bytes {head!r} are no Dask frame"
            )


def _is_handshake(body: bytes) -> bool:
    """True if ``body`` has the layout of a Dask message (distributed.protocol.utils.pack_frames: the frame
    count, each frame's length, the frames), as the handshake a Dask comm sends first."""
    if len(body) < 8:
        return False
    (count,) = struct.unpack_from("Q", body)
    if not 1 <= count <= 64 or len(body) < 8 * (count + 1):
        return False
    lengths = struct.unpack_from(f"{count}Q", body, 8)
    return 8 * (count + 1) + sum(lengths) == len(body)


def _in_thread(fn, seconds: float):
    """``fn()`` run in a daemon thread joined for ``seconds``: (value, None), (None, exception) or (None, None)."""
    box: dict = {}

    def run() -> None:
        try:
            box["value"] = fn()
        except Exception as exc:
            box["error"] = exc
        if box.get("abandoned") and "value" in box:
            with contextlib.suppress(Exception):
                box["value"].close()

    t = threading.Thread(target=run, name="ptp-drake-connect", daemon=True)
    t.start()
    t.join(max(0.0, seconds))
    box["abandoned"] = t.is_alive()
    return box.get("value"), box.get("error")


def connect(address: str):
    """A ``distributed.Client`` on the scheduler at ``address`` with at least one worker; ConfigError (one line)
    if the address does not answer as a Dask scheduler within SCHEDULER_TIMEOUT_S, or the client or a worker
    does not come within SCHEDULER_TIMEOUT_S more."""
    scheme, host, port = check_scheduler_address(address)
    _probe(address, scheme, host, port, time.monotonic() + SCHEDULER_TIMEOUT_S)
    dist = _distributed()  # imported once the address answers: 1-3 s here, outside the next bound
    if scheme == "tls" and dist.Security().tls_ca_file is None:
        raise ConfigError(
            f"scheduler: {address}: tls:// needs the cluster's certificates in Dask's configuration "
            "(distributed.comm.tls.ca-file, .client.cert, .client.key); none is set"
        )
    deadline = time.monotonic() + SCHEDULER_TIMEOUT_S
    left = SCHEDULER_TIMEOUT_S
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": f"{max(left, 0.1):.3f}s"}):
        client, error = _in_thread(lambda: dist.Client(address, timeout=max(left, 0.1)), left)
    if client is None:
        why = f"{type(error).__name__}: {str(error)[:80]}" if error is not None else "no answer"
        raise ConfigError(f"scheduler: cannot connect to {address} within {SCHEDULER_TIMEOUT_S:g} s ({why})")
    try:
        client.wait_for_workers(1, timeout=max(deadline - time.monotonic(), 0.1))
    except Exception:
        quiet_close(client)
        raise ConfigError(
            f"scheduler: the Dask scheduler at {address} has no worker (waited {SCHEDULER_TIMEOUT_S:g} s); "
            "start one with dask worker " + address
        ) from None
    return client


@contextlib.contextmanager
def _children_ignore_sigint() -> Iterator[None]:
    """Processes started inside the block ignore SIGINT; a SIGINT meanwhile is held and delivered at its end."""
    try:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: leave the signals alone
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # a held Ctrl-C is raised here


def local_client(workers: int):
    """(Client, LocalCluster) of ``workers`` single-threaded worker processes on 127.0.0.1 that ignore SIGINT."""
    dist = _distributed()
    cluster = None
    try:
        with _children_ignore_sigint():
            cluster = dist.LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.CRITICAL,  # a worker closed with its scheduler logs errors
            )
        return dist.Client(cluster), cluster
    except BaseException:
        quiet_close(None, cluster)
        raise


def quiet_close(client, cluster=None) -> None:
    """Close ``client`` and ``cluster`` with SIGINT ignored and distributed's loggers silent."""
    if client is None and cluster is None:
        return
    loggers = [logging.getLogger(n) for n in _QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:
        old = None
    try:
        for lg in loggers:
            lg.setLevel(logging.CRITICAL + 1)
        for obj in (client, cluster):
            if obj is not None:
                with contextlib.suppress(Exception):
                    obj.close(timeout=CLOSE_TIMEOUT_S)
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)
        if old is not None:
            signal.signal(signal.SIGINT, old)


def run_tasks(client, fn, tasks: list, on_result) -> None:
    """``on_result(fn(task))`` for every task, as they complete on ``client``'s workers; a Ctrl-C or an error
    cancels the rest."""
    as_completed = _distributed().as_completed
    futures = client.map(fn, tasks, pure=False)
    try:
        for fut in as_completed(futures):
            on_result(fut.result())
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(futures)
        raise
