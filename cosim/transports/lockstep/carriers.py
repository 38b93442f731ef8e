"""How the data frames of a multi-process run travel: inside the lockstep channel's TICK
datagrams (`Inline`, the udp_multicast backend), or on a CAN bus of their own with only a
digest of each in the TICK (`OnBus`, SocketCAN's vcan0, where candump sees them).

Either way a participant ends each tick with the frames every other one sent in it, exactly:
a frame is never lost into the next tick, and a frame that no participant of the run sent
(a second sender of one of its IDs on vcan0) stops the run, naming it.
"""

from __future__ import annotations

import socket
from collections import Counter, deque
from collections.abc import Collection, Sequence

import can

from cosim.errors import SimulationError
from cosim.transports.lockstep import wire
from cosim.transports.lockstep.channel import widen

#: Ticks a follower keeps a frame no TICK has claimed before it takes it as foreign.
UNCLAIMED = 1000

#: One participant's frames of a tick: (sender, frames, their bytes in a TICK).
Section = tuple[int, int, bytes]


class Inline:
    """The frames inside the TICK datagrams. ``wanted``: the standard IDs this participant
    takes in (None: all)."""

    carried = True

    def __init__(self, wanted: Collection[int] | None = None):
        self.wanted = None if wanted is None else frozenset(wanted)
        self._bits = None if self.wanted is None else wire.id_bits(self.wanted)

    def send(self, frames: Sequence[can.Message]) -> bytes:
        return wire.frames_payload(frames)

    def ready(self, sections: Sequence[Section]) -> bool:
        return True

    def take(self, sections: Sequence[Section], t: float) -> tuple[list, list]:
        """The frames of the sections (stamped ``t``, the time they were sent), and the
        foreign ones (never, here)."""
        frames: list[can.Message] = []
        for _, count, payload in sections:
            frames += wire.read_frames(payload, count, t, self.wanted)
        return frames, []

    def frames_of(self, payload: bytes, count: int, skip: int, t: float) -> list[can.Message]:
        """The frames of a TICK's ``count`` sections but sender ``skip``'s, stamped ``t``,
        in canonical order (the kernel's helper reads them where it is built)."""
        return wire.tick_frames(payload, count, skip, t, self.wanted, self._bits)

    def discard(self) -> None:
        pass

    def close(self) -> None:
        pass


def _words(ids: Collection[tuple[int, bool]]) -> frozenset[int]:
    return frozenset((i & 0x1FFFFFFF) | (wire.EXTENDED if ext else 0) for i, ext in ids)


class OnBus:
    """The frames on a CAN bus of their own, their digests in the TICKs. ``known``: the (ID,
    extended) pairs of the run's DBC; a frame of another ID is foreign (kept apart, never a
    node's input), one of a known ID that no TICK announced is a second sender and stops
    the run. ``hears``: the pairs ``bus`` was opened to pass (its filters), if not all.

    A participant of the lockstep is never more than a tick behind the others, so a frame
    waiting since before its last tick that no TICK claimed is surely a stray. A follower
    (``follower``) may lag the run by many ticks: it keeps the frames of the ticks ahead,
    and gives one that no TICK claimed for `UNCLAIMED` ticks as foreign, never stopping."""

    carried = False

    def __init__(
        self,
        bus: can.BusABC,
        known: Collection[tuple[int, bool]],
        channel: str,
        hears: Collection[tuple[int, bool]] | None = None,
        follower: bool = False,
    ):
        self.bus = bus
        self.follower = follower
        if isinstance(getattr(bus, "socket", None), socket.socket):
            widen(bus.socket)  # a follower late by many ticks: their frames kept
        self.known = _words(known)
        self.hears = self.known if hears is None else _words(hears)
        self.channel = channel
        self.pending: deque[tuple] = deque()  # (frame, digest, takes done when it came)
        self.foreign: list[can.Message] = []
        self.taken = 0

    def send(self, frames: Sequence[can.Message]) -> bytes:
        for frame in frames:
            try:
                self.bus.send(frame)
            except can.CanError as exc:
                raise SimulationError(f"cannot send on {self.channel}: {exc}") from None
        return wire.frames_payload(frames, carried=False)

    def fileno(self) -> int:
        return self.bus.fileno()

    def _read(self) -> None:
        recv, generation = self.bus.recv, self.taken
        while (frame := recv(0.0)) is not None:
            word, crc = wire.digest(frame)
            if word in self.known and not frame.is_error_frame:
                self.pending.append((frame, (word, crc), generation))
            else:
                self.foreign.append(frame)

    def _expected(self, sections: Sequence[Section]) -> Counter:
        hears = self.hears
        return Counter(
            w for _, n, payload in sections for w in wire.read_digests(payload, n) if w[0] in hears
        )

    def _match(self, expected: Counter) -> tuple[list, list] | None:
        """The pending frames the TICKs announce, earliest first, and the others; None if
        some have not come yet. Frames of the next tick may already be waiting: a faster
        participant can be one tick ahead."""
        want, taken, rest = Counter(expected), [], []
        for entry in self.pending:
            if want[entry[1]] > 0:
                want[entry[1]] -= 1
                taken.append(entry)
            else:
                rest.append(entry)
        return None if +want else (taken, rest)

    def ready(self, sections: Sequence[Section]) -> bool:
        """Whether the frames the sections announce (of the IDs this participant hears) are
        all in."""
        self._read()
        return self._match(self._expected(sections)) is not None

    def take(self, sections: Sequence[Section], t: float) -> tuple[list, list]:
        """The frames the TICKs announce, checked against their digests, and the foreign
        frames heard meanwhile. A frame of a known ID that was already waiting before the
        last tick and belongs to neither came from outside the run: that stops it."""
        found = self._match(self._expected(sections))
        assert found is not None, "take() before ready()"
        taken, rest = found
        if self.follower:
            old = [e for e in rest if e[2] < self.taken - UNCLAIMED]
            self.foreign += [e[0] for e in old]
            rest = [e for e in rest if e[2] >= self.taken - UNCLAIMED]
        stray = None if self.follower else next((e for e in rest if e[2] < self.taken), None)
        if stray is not None:
            raise SimulationError(
                f"a frame on {self.channel} that no node of this run sent (ID 0x"
                f"{stray[1][0] & 0x1FFFFFFF:X}): another sender on the bus? Give this run a "
                "bus of its own (--channel)"
            )
        self.pending = deque(rest)
        self.taken += 1
        frames = [e[0] for e in taken]
        foreign, self.foreign = self.foreign, []
        for frame in (*frames, *foreign):  # stamped with the tick's time, as on every bus
            frame.timestamp = t
        return frames, foreign

    def discard(self) -> None:
        """Drops every frame heard so far (a follower's, from before the run it follows)."""
        self._read()
        self.pending.clear()
        self.foreign = []

    def close(self) -> None:
        self.bus.shutdown()
