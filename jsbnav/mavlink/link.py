"""MAVLink transports: pymavlink's connection-string grammar at the edge, faults reported once.

``open_link(url)`` accepts ``udpout:HOST:PORT``, ``udpin:HOST:PORT`` (or ``udp:``), ``tcp:HOST:PORT`` (client;
connects late and reconnects), ``tcpin:HOST:PORT`` (server; any number of clients) and, through
pymavlink's mavutil, a serial device (``/dev/ttyUSB0`` or ``/dev/ttyUSB0,57600``).
A link never blocks the simulation and never raises for a peer's fault: no listener, a refused or
dropped connection, garbage on the wire. Each kind of problem is reported once per link and run
through the ``report`` callback, however often it comes back; the summary counts every occurrence.
A UDP link counts the datagrams the kernel dropped because its receive buffer was full (Linux's
SO_MEMINFO: what a consumer sent faster than jsbnav read it); a TCP link can say how many bytes
wait unread in its sockets (TCP has flow control: a consumer that sends faster waits, nothing drops).
"""

from __future__ import annotations

import errno
import fcntl
import select
import socket
import sys
import termios
import time
from collections.abc import Callable

from ..errors import JsbnavError

__all__ = ["Link", "open_link", "check_url", "LinkError"]

Report = Callable[[str, str], None]  # (url, message)


class LinkError(JsbnavError):
    """A connection string that cannot be opened at all (bad syntax, address in use)."""


def _host_port(url: str, rest: str) -> tuple[int, tuple]:
    """HOST:PORT as (address family, socket address), the host resolved once here (a lookup that
    fails is a clear error, not a retry). HOST is an IPv4 address, an IPv6 one in brackets
    (``udpout:[::1]:14550``, as in URLs: the brackets keep its colons apart from the port's) or a
    name, which resolves to its IPv4 address when it has one (as pymavlink's links do), else to
    its IPv6 one."""
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise LinkError(f"{url}: expected HOST:PORT after the scheme, with PORT in 1..65535, e.g. udpout:127.0.0.1:14550")
    if host.startswith("[") and host.endswith("]"):
        try:
            info = socket.getaddrinfo(host[1:-1], int(port), socket.AF_INET6, socket.SOCK_DGRAM, 0, socket.AI_NUMERICHOST)
        except (OSError, UnicodeError):
            raise LinkError(f"{url}: {host} is not an IPv6 address") from None
        return socket.AF_INET6, info[0][4]
    if ":" in host:
        raise LinkError(f"{url}: an IPv6 address goes in brackets, e.g. udpout:[::1]:14550")
    try:
        return socket.AF_INET, (socket.gethostbyname(host or "0.0.0.0"), int(port))
    except (OSError, UnicodeError):
        pass
    try:
        info = socket.getaddrinfo(host, int(port), socket.AF_INET6, socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as exc:
        raise LinkError(f"{url}: cannot resolve host {host!r}: {getattr(exc, 'strerror', None) or exc}") from None
    return socket.AF_INET6, info[0][4]


class Link:
    """One transport. ``send`` and ``receive`` never block; ``receive`` returns b"" when idle."""

    def __init__(self, url: str, report: Report):
        self.url = url
        self._report = report
        self.problem_counts: dict[str, int] = {}
        self.bytes_sent = 0
        self.bytes_received = 0
        self.dropped_datagrams = 0  # UDP: what the kernel dropped, its receive buffer full

    def waiting(self) -> bool:
        """Whether something waits to be read now (a poll that stopped early asks)."""
        sockets = self._data_sockets()
        return bool(sockets) and bool(select.select(sockets, [], [], 0)[0])

    def unread_bytes(self) -> int:
        """Bytes waiting in the link's stream sockets (TCP); 0 where they cannot be counted (UDP:
        the kernel gives the size of the next datagram only)."""
        return 0

    def _data_sockets(self) -> list:
        return self.selectables()

    def problem(self, kind: str, message: str) -> None:
        self.problem_counts[kind] = self.problem_counts.get(kind, 0) + 1
        if self.problem_counts[kind] == 1:
            self._report(self.url, message)

    def receive_chunks(self, max_bytes: int = 65536) -> list[tuple[object, bytes]]:
        """What arrived, as (peer, bytes) pairs: one parser per peer keeps streams apart. A stream
        (TCP, serial) gives at most ``max_bytes`` a peer, the rest waits in its socket; a datagram
        comes whole, whatever its size."""
        data = self.receive(max_bytes)
        return [(None, data)] if data else []

    def selectables(self) -> list:
        """What ``select`` can wait on until something arrives (a lockstep waits on it)."""
        return []

    @property
    def peers(self) -> int:
        """Peers connected now (TCP) or heard from (udpin); 1 for links that always have their peer."""
        return 1

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def receive(self, max_bytes: int = 65536) -> bytes:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


# Linux's SO_MEMINFO (asm-generic/socket.h; Python's socket module does not name it): the socket's
# memory counters, of which the ninth (SK_MEMINFO_DROPS) counts the datagrams it dropped, its
# receive buffer full, since it was opened.
_SO_MEMINFO = 55
_MEMINFO_DROPS = 8


class _Datagrams(Link):
    """What both UDP links share: the kernel's count of the datagrams the socket dropped."""

    _sock: socket.socket
    _drops_counted = sys.platform.startswith("linux")

    def _update_drops(self) -> None:
        """Read the kernel's drop count; said once when it first grows, counted in the summary.
        Called after a read that got datagrams and at close, not on every poll (a lockstep polls
        many times a frame): a datagram is dropped only when the buffer is full, so a drop is always
        followed by datagrams waiting, whose read counts it."""
        if not self._drops_counted:
            return
        try:
            info = self._sock.getsockopt(socket.SOL_SOCKET, _SO_MEMINFO, 4 * (_MEMINFO_DROPS + 1))
        except OSError:  # a kernel before 4.6
            self._drops_counted = False
            return
        dropped = int.from_bytes(info[4 * _MEMINFO_DROPS:4 * (_MEMINFO_DROPS + 1)], sys.byteorder)
        if dropped > self.dropped_datagrams:
            self.dropped_datagrams = dropped
            self.problem("dropped", "the kernel dropped datagrams a consumer sent faster than jsbnav read them "
                                    "(its receive buffer was full); counted in mavlink.links[].dropped_datagrams")

    def close(self) -> None:
        if self._sock.fileno() >= 0:
            self._update_drops()  # the last ones too
        self._sock.close()


class _UdpOut(_Datagrams):
    """Sends to a fixed address; replies from the peer are read from the same socket."""

    def __init__(self, url: str, report: Report, family: int, address: tuple):
        super().__init__(url, report)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        try:
            self._sock.connect(address)  # connected: ICMP "port unreachable" comes back as ECONNREFUSED
        except OSError as exc:
            self._sock.close()
            raise LinkError(f"{url}: {exc.strerror}") from None

    def send(self, data: bytes) -> None:
        try:
            self._sock.send(data)
            self.bytes_sent += len(data)
        except ConnectionRefusedError:  # an earlier datagram found no listener; only a reply proves one
            self.problem("refused", "no listener (port unreachable); still sending")
        except BlockingIOError:
            self.problem("full", "send buffer full; dropping packets")
        except OSError as exc:
            self.problem("error", f"send failed: {exc.strerror}")

    def receive(self, max_bytes: int = 65536) -> bytes:
        try:
            data = self._sock.recv(65536)
        except (BlockingIOError, ConnectionRefusedError):
            return b""
        except OSError as exc:
            self.problem("error", f"receive failed: {exc.strerror}")
            return b""
        self._update_drops()  # what could not wait while jsbnav was not reading
        self.bytes_received += len(data)
        return data

    def selectables(self) -> list:
        return [self._sock]


class _UdpIn(_Datagrams):
    """Listens; sends to every peer it has heard from (none yet: nothing goes out)."""

    def __init__(self, url: str, report: Report, family: int, address: tuple):
        super().__init__(url, report)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        try:
            self._sock.bind(address)
        except OSError as exc:
            self._sock.close()
            raise LinkError(f"{url}: cannot listen: {exc.strerror}") from None
        self._peers: list[tuple] = []

    def send(self, data: bytes) -> None:
        if not self._peers:
            self.problem("no-peer", "no peer has sent anything yet; nothing is sent until one does")
            return
        for peer in self._peers:
            try:
                self._sock.sendto(data, peer)
                self.bytes_sent += len(data)
            except OSError as exc:
                self.problem("error", f"send to {peer[0]}:{peer[1]} failed: {exc.strerror}")

    def receive(self, max_bytes: int = 65536) -> bytes:
        return b"".join(data for _, data in self.receive_chunks())

    def receive_chunks(self, max_bytes: int = 65536) -> list[tuple[object, bytes]]:
        chunks = []
        for _ in range(64):  # one datagram per call; a bounded batch per poll
            try:
                data, peer = self._sock.recvfrom(65536)
            except (BlockingIOError, ConnectionRefusedError):
                break
            except OSError as exc:
                self.problem("error", f"receive failed: {exc.strerror}")
                break
            if peer not in self._peers:
                self._peers.append(peer)
            self.bytes_received += len(data)
            chunks.append((peer, data))
        if chunks:
            self._update_drops()  # what could not wait while jsbnav was not reading
        return chunks

    def selectables(self) -> list:
        return [self._sock]

    @property
    def peers(self) -> int:
        return len(self._peers)


class _TcpClient(Link):
    """Connects without blocking; while not connected, data is dropped and a retry made each second
    of ``clock`` (the wall clock's, or the flight's for a peer in lockstep with it: ``unit`` says which)."""

    RETRY_S = 1.0

    def __init__(self, url: str, report: Report, family: int, address: tuple, clock: Callable[[], float], unit: str):
        super().__init__(url, report)
        self._family, self._address = family, address
        self._clock = clock
        self._retrying = f"retrying every {self.RETRY_S:g} {unit}"
        self._sock: socket.socket | None = None
        self._connected = False
        self._next_try = 0.0
        self._out = _StreamOut()
        self._announced = False
        self._connect()

    def _connect(self) -> None:
        self._next_try = self._clock() + self.RETRY_S
        sock = socket.socket(self._family, socket.SOCK_STREAM)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        code = sock.connect_ex(self._address)
        if code not in (0, errno.EINPROGRESS):
            sock.close()
            self.problem("down", f"cannot connect ({errno.errorcode.get(code, code)}); {self._retrying}")
            return
        self._sock, self._connected = sock, code == 0

    def _ready(self) -> bool:
        if self._sock is None:
            if self._clock() >= self._next_try:
                self._connect()
            return False
        if not self._connected:
            code = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if code == errno.EINPROGRESS or code == 0 and not _writable(self._sock):
                return False
            if code != 0:
                self._drop("down", f"cannot connect ({errno.errorcode.get(code, code)}); {self._retrying}")
                return False
            self._connected = True
            if (self.problem_counts.get("down") or self.problem_counts.get("lost")) and not self._announced:
                self._announced = True  # once: a peer that comes and goes is counted, not narrated
                self._report(self.url, "connected")
        return True

    def _drop(self, kind: str, message: str) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock, self._connected = None, False
        self._out.clear()  # a new connection starts at a packet boundary
        self._next_try = self._clock() + self.RETRY_S
        self.problem(kind, message)

    def send(self, data: bytes) -> None:
        if not self._ready():
            return
        try:
            taken, dropped = self._out.push(self._sock, data)
        except OSError as exc:
            self._drop("lost", f"connection lost ({exc.strerror}); reconnecting")
            return
        self.bytes_sent += taken  # what the socket accepted, not what waits in the queue
        if dropped:
            self.problem("full", "peer is not reading; dropping whole packets")

    def receive(self, max_bytes: int = 65536) -> bytes:
        if not self._ready():
            return b""
        try:
            data = self._sock.recv(max_bytes)
        except BlockingIOError:
            return b""
        except OSError as exc:
            self._drop("lost", f"connection lost ({exc.strerror}); reconnecting")
            return b""
        if not data:
            self._drop("lost", "peer closed the connection; reconnecting")
            return b""
        self.bytes_received += len(data)
        return data

    def selectables(self) -> list:
        return [self._sock] if self._sock is not None and self._connected else []

    def unread_bytes(self) -> int:
        return sum(_queued(sock) for sock in self.selectables())

    @property
    def peers(self) -> int:
        return int(self._connected)

    def close(self) -> None:
        if self._sock is not None:
            self._out.drain(self._sock)
            self._sock.close()


class _TcpServer(Link):
    """Listens; every accepted client gets every packet; a client that leaves is dropped."""

    def __init__(self, url: str, report: Report, family: int, address: tuple):
        super().__init__(url, report)
        self._server = socket.socket(family, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.setblocking(False)
        try:
            self._server.bind(address)
            self._server.listen(8)
        except OSError as exc:
            self._server.close()
            raise LinkError(f"{url}: cannot listen: {exc.strerror}") from None
        self._clients: list[socket.socket] = []
        self._out: dict[socket.socket, _StreamOut] = {}
        self.accepted = 0  # clients accepted so far: a new one can be told apart from one that stayed
        self._next_accept_s = 0.0

    ACCEPT_EVERY_S = 0.01  # a lockstep calls in here thousands of times a second; clients come rarely

    def _accept(self) -> None:
        now = time.monotonic()
        if now < self._next_accept_s:
            return
        self._next_accept_s = now + self.ACCEPT_EVERY_S
        while True:
            try:
                client, _ = self._server.accept()
            except (BlockingIOError, OSError):
                return
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._clients.append(client)
            self._out[client] = _StreamOut()
            self.accepted += 1

    def _remove(self, client: socket.socket) -> None:
        self._clients.remove(client)
        self._out.pop(client, None)
        client.close()
        self.problem("left", "a client left")

    def send(self, data: bytes) -> None:
        self._accept()
        if not self._clients:
            self.problem("no-client", "no client connected yet; nothing is sent until one does")
            return
        for client in list(self._clients):
            try:
                taken, dropped = self._out[client].push(client, data)
            except OSError:
                self._remove(client)
                continue
            self.bytes_sent += taken
            if dropped:
                self.problem("full", "a client is not reading; dropping whole packets")

    def receive(self, max_bytes: int = 65536) -> bytes:
        return b"".join(data for _, data in self.receive_chunks(max_bytes))

    def receive_chunks(self, max_bytes: int = 65536) -> list[tuple[object, bytes]]:
        self._accept()
        chunks = []
        for client in list(self._clients):
            try:
                data = client.recv(max_bytes)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if not data:
                self._remove(client)
                continue
            self.bytes_received += len(data)
            chunks.append((client.fileno(), data))
        return chunks

    def selectables(self) -> list:
        return [self._server, *self._clients]

    def _data_sockets(self) -> list:
        return list(self._clients)  # a client waiting to be accepted is not data

    def unread_bytes(self) -> int:
        return sum(_queued(client) for client in self._clients)

    @property
    def peers(self) -> int:
        self._accept()
        return len(self._clients)

    def close(self) -> None:
        for client in self._clients:
            self._out[client].drain(client)
            client.close()
        self._server.close()


class _Mavutil(Link):
    """Anything else pymavlink opens (serial devices): raw bytes through mavutil's file object."""

    def __init__(self, url: str, report: Report):
        super().__init__(url, report)
        from pymavlink import mavutil  # it opens serial devices with pyserial, a dependency of jsbnav

        device, _, baud = url.partition(",")
        try:
            self._conn = mavutil.mavlink_connection(device, baud=int(baud) if baud else 115200, autoreconnect=True)
            self._conn.port.write_timeout = 0  # never block the simulation on a device nobody reads
        except (OSError, ValueError) as exc:
            raise LinkError(f"{url}: cannot open: {exc}") from None

    def send(self, data: bytes) -> None:
        import serial

        try:
            self._conn.write(data)
            self.bytes_sent += len(data)
        except serial.SerialTimeoutException:
            self.problem("full", "the device is not taking data; dropping packets")
        except (OSError, serial.SerialException) as exc:
            self.problem("error", f"write failed: {exc}")

    def receive(self, max_bytes: int = 65536) -> bytes:
        try:
            data = self._conn.recv(max_bytes)
        except OSError as exc:
            self.problem("error", f"read failed: {exc}")
            return b""
        data = data.encode("latin-1") if isinstance(data, str) else bytes(data or b"")
        self.bytes_received += len(data)
        return data

    def selectables(self) -> list:
        fd = getattr(self._conn, "fd", None)
        return [fd] if fd is not None else []

    def close(self) -> None:
        self._conn.close()


class _StreamOut:
    """Outgoing bytes of one TCP connection, sent without blocking and never cut inside a packet.

    What the socket does not take now waits here; past ``LIMIT`` (the peer is not reading) new
    packets are dropped whole, so the peer's parser never sees half a message.
    """

    LIMIT = 1 << 20

    def __init__(self):
        self._buffer = bytearray()

    def push(self, sock: socket.socket, data: bytes) -> tuple[int, bool]:
        """Queue ``data`` and send what the socket takes now: (bytes it took, whether ``data``
        was dropped because the queue is full)."""
        dropped = len(self._buffer) + len(data) > self.LIMIT
        if not dropped:
            self._buffer += data
        return self.flush(sock), dropped

    def flush(self, sock: socket.socket) -> int:
        taken = 0
        while self._buffer:
            try:
                n = sock.send(self._buffer)
            except BlockingIOError:
                break
            del self._buffer[:n]  # OSError (peer gone) goes to the caller
            taken += n
        return taken

    def drain(self, sock: socket.socket, seconds: float = 1.0) -> None:
        """At the end: give a reading peer up to ``seconds`` to take what is queued."""
        deadline = time.monotonic() + seconds
        try:
            while self._buffer and time.monotonic() < deadline:
                if select.select([], [sock], [], max(0.0, deadline - time.monotonic()))[1]:
                    self.flush(sock)
        except OSError:
            pass  # the peer is gone: nothing more can reach it

    def clear(self) -> None:
        self._buffer.clear()


def _writable(sock: socket.socket) -> bool:
    return bool(select.select([], [sock], [], 0)[1])


def _queued(sock: socket.socket) -> int:
    """Bytes received on a stream socket and not read yet (FIONREAD); 0 if it cannot say."""
    try:
        return int.from_bytes(fcntl.ioctl(sock.fileno(), termios.FIONREAD, bytes(4)), sys.byteorder)
    except OSError:
        return 0


_NEEDS_HOST = ("udpout", "tcp")  # where to send: 0.0.0.0 is nowhere


def check_url(url: str) -> None:
    """A LinkError unless ``open_link`` could try ``url``: the scheme, HOST:PORT with a port in
    1..65535 (and a host where it must send), the host resolved; nothing is opened."""
    scheme, sep, rest = url.partition(":")
    if sep and scheme in ("udpout", "udpin", "udp", "tcp", "tcpin"):
        host, _, _ = rest.rpartition(":")
        _host_port(url, rest)
        if scheme in _NEEDS_HOST and not host:
            raise LinkError(f"{url}: {scheme} needs the HOST to send to, e.g. {scheme}:127.0.0.1{rest}")
        return
    if url.startswith("/dev/") or url.upper().startswith("COM"):
        return
    open_link(url, lambda u, m: None, lambda: 0.0)  # raises: not a connection string


def open_link(url: str, report: Report, clock: Callable[[], float], clock_unit: str = "s") -> Link:
    """Open one link from a pymavlink-style connection string (see the module docstring).
    ``clock`` times a TCP client's retries, in ``clock_unit`` (said in its report)."""
    scheme, sep, rest = url.partition(":")
    if sep and scheme == "udpout":
        return _UdpOut(url, report, *_host_port(url, rest))
    if sep and scheme in ("udpin", "udp"):  # pymavlink reads a bare udp: as listening
        return _UdpIn(url, report, *_host_port(url, rest))
    if sep and scheme == "tcp":
        return _TcpClient(url, report, *_host_port(url, rest), clock=clock, unit=clock_unit)
    if sep and scheme == "tcpin":
        return _TcpServer(url, report, *_host_port(url, rest))
    if url.startswith("/dev/") or url.upper().startswith("COM"):
        return _Mavutil(url, report)
    raise LinkError(
        f"{url}: not a connection string jsbnav can open "
        "(udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device)"
    )
