"""A small transport interface in front of Zenoh.

The node and the store talk to :class:`Transport` only, so their logic runs
in-process against :class:`MemoryBus` (like httpx's ``MockTransport``), while
:class:`ZenohTransport` is the real thing. Every callback a transport calls
must only enqueue: it runs on a transport thread.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import zenoh

__all__ = [
    "Closeable",
    "Inbox",
    "Incoming",
    "IncomingQuery",
    "MemoryBus",
    "MemoryTransport",
    "Publisher",
    "Reply",
    "Transport",
    "ZenohTransport",
]


class Closeable(Protocol):
    def close(self) -> None: ...


@dataclass(frozen=True)
class Incoming:
    """A received sample: a put (``delete`` False) or a delete."""

    key: str
    payload: bytes
    delete: bool = False


@dataclass(frozen=True)
class Reply:
    key: str
    payload: bytes
    ok: bool = True


class IncomingQuery(Protocol):
    """A query to answer: reply any number of times, then :meth:`finish`."""

    @property
    def key(self) -> str: ...
    @property
    def params(self) -> dict[str, str]: ...
    def reply(self, key: str, payload: bytes) -> None: ...
    def reply_err(self, payload: bytes) -> None: ...
    def finish(self) -> None: ...


class Inbox(Protocol):
    """A subscription read by its owner's thread (:meth:`Transport.inbox`)."""

    def take(self, limit: int) -> list[Incoming]:
        """What arrived since the last call, in arrival order, at most ``limit``
        messages (never blocks)."""
        ...

    def close(self) -> None: ...


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...
    @property
    def matching(self) -> bool:
        """Whether a subscriber (or, for storage keys, a storage) matches."""
        ...

    def close(self) -> None: ...


class Transport(Protocol):
    """What the node and the store need from a pub/sub/query network."""

    @property
    def zid(self) -> str: ...
    def publisher(self, key: str, *, express: bool = False, droppable: bool = False) -> Publisher:
        """``express``: send at once instead of batching (latency over throughput).
        ``droppable``: when a subscriber stops reading, drop what it cannot take
        (Zenoh ``CongestionControl.DROP``) instead of blocking the caller and,
        after ``block.wait_before_close`` (5 s), closing the whole transport to
        that peer with everything in flight both ways (``BLOCK``, the default)."""
        ...

    def put(self, key: str, payload: bytes) -> None: ...
    def subscribe(self, key_expr: str, callback: Callable[[Incoming], None]) -> Closeable: ...
    def inbox(self, key_expr: str, capacity: int) -> Inbox:
        """Subscribe without a callback to what *other* transports publish (this
        one's own puts never arrive: its owner could not take them while it
        waits in a put on a full inbox): it waits, at most ``capacity``
        messages (beyond, the link waits, as for a slow reader), until the
        owner's :meth:`Inbox.take`. For a stream its reader takes when it is
        ready anyway: no Python call on a transport thread per message."""
        ...

    def serve(
        self, key_expr: str, callback: Callable[[IncomingQuery], None], *, complete: bool = False
    ) -> Closeable: ...
    def get(self, selector: str, *, timeout: float = 2.0) -> list[Reply]: ...
    def token(self, key: str) -> Closeable: ...
    def watch(self, key_expr: str, callback: Callable[[str, bool], None]) -> Closeable:
        """Liveliness of tokens matching ``key_expr``: ``callback(key, alive)``, first
        for the tokens alive already, then on every change."""
        ...

    def wait_queryable(self, key_expr: str, timeout: float) -> bool:
        """Wait until a queryable matching ``key_expr`` is known; False on timeout."""
        ...

    def close(self) -> None: ...


# --------------------------------------------------------------------- Zenoh


def _matching(status: object) -> bool:
    # the stubs say bool; 1.10 returns a MatchingStatus
    return bool(getattr(status, "matching", status))


class _ZQuery:
    def __init__(self, q: zenoh.Query) -> None:
        # zenoh's stubs leave several methods untyped: hold the objects as Any
        self._q: Any = q
        self.key = str(q.key_expr)
        params: Any = q.parameters
        self.params: dict[str, str] = {str(k): str(v) for k, v in params}

    def reply(self, key: str, payload: bytes) -> None:
        self._q.reply(key, payload)

    def reply_err(self, payload: bytes) -> None:
        self._q.reply_err(payload)

    def finish(self) -> None:
        self._q.drop()


class _ZPublisher:
    def __init__(self, pub: zenoh.Publisher) -> None:
        self._pub: Any = pub

    def put(self, payload: bytes) -> None:
        self._pub.put(payload)

    @property
    def matching(self) -> bool:
        return _matching(self._pub.matching_status)

    def close(self) -> None:
        self._pub.undeclare()


class _ZInbox:
    def __init__(self, sub: zenoh.Subscriber[Any]) -> None:
        self._sub: Any = sub

    def take(self, limit: int) -> list[Incoming]:
        out: list[Incoming] = []
        while len(out) < limit and (s := self._sub.try_recv()) is not None:
            out.append(
                Incoming(str(s.key_expr), s.payload.to_bytes(), s.kind == zenoh.SampleKind.DELETE)
            )
        return out

    def close(self) -> None:
        self._sub.undeclare()


class _Undeclare:
    def __init__(self, obj: zenoh.Subscriber[None] | zenoh.Queryable[None]) -> None:
        self._obj: Any = obj

    def close(self) -> None:
        self._obj.undeclare()


class _Token:
    def __init__(self, tok: zenoh.LivelinessToken) -> None:
        self._tok: Any = tok

    def close(self) -> None:
        self._tok.undeclare()


class ZenohTransport:
    """:class:`Transport` over a Zenoh session (which it closes on :meth:`close`
    when ``owned``)."""

    def __init__(self, session: zenoh.Session, *, owned: bool = True) -> None:
        self.session = session
        self._owned = owned
        self._zid = str(session.zid())

    @property
    def zid(self) -> str:
        return self._zid

    def publisher(self, key: str, *, express: bool = False, droppable: bool = False) -> Publisher:
        cc = zenoh.CongestionControl.DROP if droppable else zenoh.CongestionControl.BLOCK
        return _ZPublisher(
            self.session.declare_publisher(key, congestion_control=cc, express=express)
        )

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def subscribe(self, key_expr: str, callback: Callable[[Incoming], None]) -> Closeable:
        def on_sample(s: zenoh.Sample) -> None:
            callback(
                Incoming(str(s.key_expr), s.payload.to_bytes(), s.kind == zenoh.SampleKind.DELETE)
            )

        # the callback only enqueues, so it may run on Zenoh's own thread
        # (indirect=False): one thread hop less per sample
        handler = zenoh.handlers.Callback(on_sample, indirect=False)
        return _Undeclare(self.session.declare_subscriber(key_expr, handler))

    def inbox(self, key_expr: str, capacity: int) -> Inbox:
        # Zenoh's channel: a Python callback per message costs ~7 µs of CPU on
        # Zenoh's thread (the GIL, the call), a channel ~2 µs (measured on loopback)
        return _ZInbox(
            self.session.declare_subscriber(
                key_expr,
                zenoh.handlers.FifoChannel(capacity),
                allowed_origin=zenoh.Locality.REMOTE,
            )
        )

    def serve(
        self, key_expr: str, callback: Callable[[IncomingQuery], None], *, complete: bool = False
    ) -> Closeable:
        def on_query(q: zenoh.Query) -> None:
            callback(_ZQuery(q))

        return _Undeclare(self.session.declare_queryable(key_expr, on_query, complete=complete))

    def get(self, selector: str, *, timeout: float = 2.0) -> list[Reply]:
        out = []
        for r in self.session.get(selector, timeout=timeout):
            if r.ok is not None:
                out.append(Reply(str(r.ok.key_expr), r.ok.payload.to_bytes()))
            elif r.err is not None:
                out.append(Reply("", r.err.payload.to_bytes(), ok=False))
        return out

    def token(self, key: str) -> Closeable:
        return _Token(self.session.liveliness().declare_token(key))

    def watch(self, key_expr: str, callback: Callable[[str, bool], None]) -> Closeable:
        def on_change(s: zenoh.Sample) -> None:
            callback(str(s.key_expr), s.kind == zenoh.SampleKind.PUT)

        return _Undeclare(
            self.session.liveliness().declare_subscriber(key_expr, on_change, history=True)
        )

    def wait_queryable(self, key_expr: str, timeout: float) -> bool:
        querier: Any = self.session.declare_querier(key_expr)
        try:
            found = threading.Event()

            def on_status(st: zenoh.MatchingStatus) -> None:
                if st.matching:
                    found.set()

            listener: Any = querier.declare_matching_listener(on_status)
            try:
                return _matching(querier.matching_status) or found.wait(timeout)
            finally:
                listener.undeclare()
        finally:
            querier.undeclare()

    def close(self) -> None:
        session: Any = self.session
        if self._owned and not session.is_closed():
            session.close()


# --------------------------------------------------------------------- in memory


def _intersects(a: str, b: str) -> bool:
    return bool(zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b)))


@dataclass
class _MemQuery:
    key: str
    params: dict[str, str]
    replies: list[Reply] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append(Reply(key, payload))

    def reply_err(self, payload: bytes) -> None:
        self.replies.append(Reply("", payload, ok=False))

    def finish(self) -> None:
        self.done.set()


class MemoryBus:
    """An in-process network: transports made by :meth:`transport` see each other.
    Delivery is synchronous on the publishing thread."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._subs: list[tuple[str, Callable[[Incoming], None]]] = []
        self._inboxes: list[tuple[str, str, _MemInbox]] = []  # (key expr, owner zid, inbox)
        self._queryables: list[tuple[str, Callable[[IncomingQuery], None]]] = []
        self._tokens: dict[str, int] = {}
        self._watchers: list[tuple[str, Callable[[str, bool], None]]] = []
        self._next = 0

    def transport(self) -> MemoryTransport:
        with self._lock:
            self._next += 1
            return MemoryTransport(self, f"{self._next:032x}")

    def _put(self, key: str, payload: bytes, origin: str) -> None:
        with self._lock:
            subs = [cb for ke, cb in self._subs if _intersects(ke, key)]
            subs += [
                box.put
                for ke, owner, box in self._inboxes
                if owner != origin and _intersects(ke, key)
            ]
        for cb in subs:
            cb(Incoming(key, payload))

    def _get(self, selector: str, timeout: float) -> list[Reply]:
        key, _, query = selector.partition("?")
        params = dict(p.partition("=")[::2] for p in query.split(";") if p)
        with self._lock:
            qs = [cb for ke, cb in self._queryables if _intersects(ke, key)]
        out: list[Reply] = []
        for cb in qs:
            q = _MemQuery(key, params)
            cb(q)
            q.done.wait(timeout)
            out.extend(q.replies)
        return out

    def _liveliness(self, key: str, alive: bool) -> None:
        with self._lock:
            if alive:
                self._tokens[key] = self._tokens.get(key, 0) + 1
            else:
                self._tokens[key] -= 1
                if not self._tokens[key]:
                    del self._tokens[key]
            ws = [cb for ke, cb in self._watchers if _intersects(ke, key)]
        for cb in ws:
            cb(key, alive)


class _MemHandle:
    def __init__(self, close: Callable[[], None]) -> None:
        self._close: Callable[[], None] | None = close

    def close(self) -> None:
        if self._close is not None:
            self._close()
            self._close = None


class _MemPublisher:
    def __init__(self, bus: MemoryBus, key: str, origin: str) -> None:
        self._bus = bus
        self._key = key
        self._origin = origin

    def put(self, payload: bytes) -> None:
        self._bus._put(self._key, payload, self._origin)

    @property
    def matching(self) -> bool:
        with self._bus._lock:
            return any(_intersects(ke, self._key) for ke, _ in self._bus._subs) or any(
                owner != self._origin and _intersects(ke, self._key)
                for ke, owner, _ in self._bus._inboxes
            )

    def close(self) -> None:
        pass


class _MemInbox:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[Incoming] = []
        self.handle: Closeable | None = None  # set by MemoryTransport.inbox

    def put(self, s: Incoming) -> None:
        with self._lock:
            self._items.append(s)

    def take(self, limit: int) -> list[Incoming]:
        with self._lock:
            out, self._items = self._items[:limit], self._items[limit:]
        return out

    def close(self) -> None:
        if self.handle is not None:
            self.handle.close()


class MemoryTransport:
    """:class:`Transport` on a :class:`MemoryBus`."""

    def __init__(self, bus: MemoryBus, zid: str) -> None:
        self._bus = bus
        self._zid = zid
        self._handles: list[_MemHandle] = []

    @property
    def zid(self) -> str:
        return self._zid

    def publisher(self, key: str, *, express: bool = False, droppable: bool = False) -> Publisher:
        return _MemPublisher(self._bus, key, self._zid)

    def put(self, key: str, payload: bytes) -> None:
        self._bus._put(key, payload, self._zid)

    def _register(self, lst: list[tuple[str, object]], entry: tuple[str, object]) -> Closeable:
        with self._bus._lock:
            lst.append(entry)

        def remove() -> None:
            with self._bus._lock:
                if entry in lst:
                    lst.remove(entry)

        h = _MemHandle(remove)
        self._handles.append(h)
        return h

    def subscribe(self, key_expr: str, callback: Callable[[Incoming], None]) -> Closeable:
        return self._register(self._bus._subs, (key_expr, callback))  # type: ignore[arg-type]

    def inbox(self, key_expr: str, capacity: int) -> Inbox:
        box = _MemInbox()  # unbounded: delivery here is synchronous, on the publisher
        entry = (key_expr, self._zid, box)
        with self._bus._lock:
            self._bus._inboxes.append(entry)

        def remove() -> None:
            with self._bus._lock:
                if entry in self._bus._inboxes:
                    self._bus._inboxes.remove(entry)

        box.handle = _MemHandle(remove)
        self._handles.append(box.handle)
        return box

    def serve(
        self, key_expr: str, callback: Callable[[IncomingQuery], None], *, complete: bool = False
    ) -> Closeable:
        return self._register(self._bus._queryables, (key_expr, callback))  # type: ignore[arg-type]

    def get(self, selector: str, *, timeout: float = 2.0) -> list[Reply]:
        return self._bus._get(selector, timeout)

    def token(self, key: str) -> Closeable:
        self._bus._liveliness(key, True)
        h = _MemHandle(lambda: self._bus._liveliness(key, False))
        self._handles.append(h)
        return h

    def watch(self, key_expr: str, callback: Callable[[str, bool], None]) -> Closeable:
        with self._bus._lock:
            alive = [k for k in self._bus._tokens if _intersects(key_expr, k)]
        for k in alive:
            callback(k, True)
        return self._register(self._bus._watchers, (key_expr, callback))  # type: ignore[arg-type]

    def wait_queryable(self, key_expr: str, timeout: float) -> bool:
        with self._bus._lock:
            return any(_intersects(ke, key_expr) for ke, _ in self._bus._queryables)

    def close(self) -> None:
        for h in reversed(self._handles):
            h.close()
        self._handles.clear()
