"""The host side of the link as a state machine that owns no I/O and no clock.

Framing (COBS, length byte, CRC-16/GENIBUS), sequence numbers, retransmission timers, matching of
answers to requests, the count of lost firmware frames and the urgent lane all live here; a driver
feeds it bytes and the time and writes out what it queues. Two drivers use it: :class:`htetro._link.Link`
(a reader thread and the wall clock, for a real port or the live twin) and the twin's scenario host
(``htetro.sim.host.SimHost``, on simulated time), so a figure measured on the twin went through the same
code as a command a user sends.

    core = LinkCore()
    exchange = core.start(p.HostHeartbeat(), now_s, timeout_s=2.0)
    port.write(core.take_output())
    ...
    reports = core.receive(data, now_s)   # telemetry, events, boot hellos: for the listeners
    core.poll(now_s)                      # retransmits what is due, times out what is late
    port.write(core.take_output())        # wait until core.next_deadline_s() or the next bytes
    if exchange.done: answer = exchange.result()

Main lane: one request at a time (stop-and-wait); a request is retransmitted with the same sequence
number until its answer arrives, with a timer that starts at ``rto_min_s`` above the smoothed round-trip
time and doubles on each retry (Karn's rule: retried exchanges do not update the RTT).

Urgent lane (protocol/README.md, "Urgent lane"): :meth:`LinkCore.start_urgent` sends an
``estop_urgent`` or a ``stop_urgent`` at once, whatever the main lane is doing. It first aborts the
main request in flight (its caller gets :class:`RequestAborted`) so that no copy of that request
follows the stop on the wire, and it numbers its frames in a sequence of its own that the firmware
keeps out of its duplicate window: the main lane's retransmissions are recognised as before, never
acked unseen.

Wire format: ``COBS(length, seq, msg_id, payload..., crc_hi, crc_lo) 0x00`` (protocol/README.md).
"""

from __future__ import annotations

import binascii
import random
from dataclasses import dataclass

from . import _protocol as p
from .errors import HtetroError, LinkTimeout, RequestAborted, nack_error

DELIMITER = 0
MAX_ENCODED = p.encoded_frame_bytes(p.MAX_PAYLOAD) - 1  # without the delimiter
FRAME_OVERHEAD = p.encoded_frame_bytes(0)  # bytes a frame adds: COBS, length, seq, id, CRC, 0x00
URGENT_MESSAGES = ("estop_urgent", "stop_urgent")  # what the urgent lane may carry

__all__ = ["DELIMITER", "FRAME_OVERHEAD", "MAX_ENCODED", "URGENT_MESSAGES", "Exchange", "FrameDecoder",
           "FrameError", "LinkCore", "LinkStats", "RequestAborted", "cobs_decode", "cobs_encode",
           "decode_frame", "encode_frame", "frame_crc", "reply_matches"]


class FrameError(ValueError):
    """Bytes between two delimiters that are not a valid frame."""


# ---------------------------------------------------------------------------------- framing


def frame_crc(data: bytes) -> int:
    """The frame check (CRC-16/GENIBUS: poly 0x1021, init 0xFFFF, final XOR 0xFFFF): binascii's
    CRC-CCITT at C speed, then the final XOR that makes a frame with a 0x00 appended fail."""
    return binascii.crc_hqx(data, p.FRAME_CRC_INIT) ^ p.FRAME_CRC_XOROUT


def cobs_encode(data: bytes) -> bytes:
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        i += 1
        if code == 0:
            raise FrameError("zero byte inside a COBS frame")
        end = i + code - 1
        if end > len(data):
            raise FrameError("COBS code runs past the end of the frame")
        out += data[i:end]
        i = end
        if code != 255 and i < len(data):
            out.append(0)
    return bytes(out)


def encode_frame(seq: int, msg: p.Message) -> bytes:
    """The wire bytes of one message, delimiter included."""
    payload = msg.encode()
    if len(payload) > p.MAX_PAYLOAD:
        raise FrameError(f"{msg.NAME}: payload of {len(payload)} bytes exceeds {p.MAX_PAYLOAD}")
    raw = bytes([len(payload), seq & 0xFF, msg.ID]) + payload
    crc = frame_crc(raw)
    return cobs_encode(raw + bytes([crc >> 8, crc & 0xFF])) + bytes([DELIMITER])


def decode_frame(encoded: bytes) -> tuple[int, int, bytes]:
    """(seq, msg_id, payload) of one frame given without its delimiter."""
    if len(encoded) > MAX_ENCODED:
        raise FrameError(f"frame of {len(encoded)} bytes is longer than any valid frame")
    raw = cobs_decode(encoded)
    if len(raw) < p.FRAME_HEADER_BYTES + p.FRAME_CRC_BYTES:
        raise FrameError(f"frame of {len(raw)} bytes is too short")
    body, crc = raw[:-2], (raw[-2] << 8) | raw[-1]
    if frame_crc(body) != crc:
        raise FrameError("CRC mismatch")
    payload = body[p.FRAME_HEADER_BYTES :]
    if body[0] != len(payload):
        raise FrameError(f"length byte says {body[0]}, the frame carries {len(payload)} payload bytes")
    return body[1], body[2], payload


class FrameDecoder:
    """Splits a byte stream at delimiters; survives garbage, lost bytes and oversize frames."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.errors = 0

    def feed(self, data: bytes) -> list[tuple[int, int, bytes]]:
        # Whole runs between delimiters at a time (bytes.find), the same as byte by byte: a frame that
        # grows past MAX_ENCODED is counted once and dropped up to the next delimiter.
        frames: list[tuple[int, int, bytes]] = []
        buf = self._buf
        start, n = 0, len(data)
        while True:
            end = data.find(DELIMITER, start)
            stop = n if end < 0 else end
            if stop > start and not self._discarding:
                if stop - start > MAX_ENCODED - len(buf):
                    self.errors += 1
                    self._discarding = True
                    buf.clear()
                else:
                    buf += data[start:stop]
            if end < 0:
                return frames
            if self._discarding:
                self._discarding = False
            elif buf:
                try:
                    frames.append(decode_frame(bytes(buf)))
                except FrameError:
                    self.errors += 1
            buf.clear()
            start = end + 1

    def unframed_text(self) -> str | None:
        """The bytes since the last delimiter if they are printable text (a peer that is not the
        firmware saying why, like a busy ``htetro sim serve``), else None."""
        text = bytes(self._buf).decode("ascii", "replace").strip()
        if len(text) < 4 or not all(c.isprintable() for c in text):
            return None
        return text


# ------------------------------------------------------------------------------ reply matching

_REPLY_CLASS: dict[str, type[p.Message]] = {cls.NAME: cls for cls in p.MESSAGES.values()}


def reply_matches(request: p.Message, seq: int, reply: p.Message) -> bool:
    """Whether ``reply`` answers ``request`` sent with ``seq``: the sequence number, the reply type
    the definition names for the request (or a nack), the request's message id where the reply
    carries one (ack, nack) and the parameter index where both carry one."""
    if getattr(reply, "re_seq", None) != seq:
        return False
    if isinstance(reply, p.Ack | p.Nack):
        return reply.msg_id == request.ID and (isinstance(reply, p.Nack) or request.REPLY == "ack")
    expected = _REPLY_CLASS.get(request.REPLY or "")
    if expected is None or not isinstance(reply, expected):
        return False
    index = getattr(request, "index", None)
    return index is None or getattr(reply, "index", index) == index


@dataclass
class LinkStats:
    tx_frames: int = 0
    rx_frames: int = 0
    rx_errors: int = 0  # frames that failed COBS/CRC/decoding
    rx_lost: int = 0  # gaps in the firmware's sequence numbers
    rx_mismatched: int = 0  # replies with the awaited seq but of another type or message id
    retransmits: int = 0
    rtt_last_s: float = 0.0
    rtt_min_s: float = 0.0
    srtt_s: float = 0.0
    aborted: int = 0  # main-lane requests given up for an e-stop
    urgent_frames: int = 0  # urgent-lane frames sent, retransmissions included


class Exchange:
    """One request and, once :attr:`done`, its answer or the reason it has none."""

    def __init__(self, seq: int, request: p.Message, frame: bytes, now_s: float, timeout_s: float,
                 rto_s: float, urgent: bool) -> None:
        self.seq = seq
        self.request = request
        self.frame = frame
        self.urgent = urgent
        self.started_s = now_s
        self.deadline_s = now_s + timeout_s
        self.timeout_s = timeout_s
        self.rto_s = rto_s
        self.next_send_s = now_s + rto_s
        self.sent_at_s = now_s
        self.tries = 1
        self.reply: p.Message | None = None
        self.error: HtetroError | None = None

    @property
    def done(self) -> bool:
        return self.reply is not None or self.error is not None

    def result(self) -> p.Message:
        """The answer; raises the NackError for a refusal, or why there is no answer."""
        if self.error is not None:
            raise self.error
        if self.reply is None:
            raise RuntimeError(f"{self.request.NAME}: the exchange is still running")
        if isinstance(self.reply, p.Nack):
            raise nack_error(self.request.NAME, self.reply.reason, self.reply.detail)
        return self.reply


class LinkCore:
    """The link's state: give it the time with every call, write out :meth:`take_output`."""

    def __init__(self, *, rto_min_s: float = 0.025, rto_max_s: float = 1.0,
                 first_seq: int | None = None) -> None:
        # 0 is never used: the boot hello carries re_seq 0.
        first = random.randint(1, 255) if first_seq is None else first_seq
        if not 1 <= first <= 255:
            raise ValueError(f"first_seq must be 1..255, got {first}")
        self._seq = (first - 2) % 255 + 1  # the one before first, in 1..255
        self._urgent_seq = self._seq
        self._rto_min_s = rto_min_s
        self._rto_max_s = rto_max_s
        self._rttvar_s = 0.0
        self._decoder = FrameDecoder()
        self._decode_errors = 0
        self._rx_seq: int | None = None
        self._out = bytearray()
        self._main: Exchange | None = None
        self._urgent: dict[str, Exchange] = {}  # by message: a stop and an e-stop may both be running
        self._failed: HtetroError | None = None
        self.last_sent_s: float | None = None  # when a frame last went out (the keepalive's clock)
        self.stats = LinkStats()

    # ------------------------------------------------------------------------------ sending

    @property
    def rto_s(self) -> float:
        return min(self._rto_max_s, max(self._rto_min_s, self.stats.srtt_s + 4 * self._rttvar_s))

    @property
    def busy(self) -> bool:
        """A main-lane request is waiting for its answer."""
        return self._main is not None and not self._main.done

    def start(self, msg: p.Message, now_s: float, timeout_s: float) -> Exchange:
        """Queue a command or query on the main lane. One at a time: the driver serialises them."""
        if msg.NAME in URGENT_MESSAGES:
            return self.start_urgent(msg, now_s, timeout_s)
        if self.busy:
            raise RuntimeError(f"{msg.NAME}: {self._main.request.NAME if self._main else '?'} is in flight")
        self._check_not_failed()
        self._seq = self._seq % 255 + 1  # 1..255, never 0
        ex = Exchange(self._seq, msg, encode_frame(self._seq, msg), now_s, timeout_s, self.rto_s,
                      urgent=False)
        self._main = ex
        self._queue(ex.frame, now_s, leading_delimiter=self.stats.tx_frames == 0)
        return ex

    def start_urgent(self, msg: p.Message, now_s: float, timeout_s: float) -> Exchange:
        """Send an urgent-lane message now: the main request in flight is aborted first (its frames
        are all before this one on the wire). An urgent exchange already running is sent again and
        shared, not duplicated."""
        if msg.NAME not in URGENT_MESSAGES:
            raise ValueError(f"{msg.NAME} does not travel on the urgent lane")
        self._check_not_failed()
        main = self._main
        if main is not None and not main.done:
            main.error = RequestAborted(
                f"{main.request.NAME} abandoned: an e-stop went out before its answer came "
                "(the firmware may or may not have run it; the robot is in ESTOP)")
            self.stats.aborted += 1
        ex = self._urgent.get(msg.NAME)
        if ex is None or ex.done:
            self._urgent_seq = self._urgent_seq % 255 + 1
            ex = Exchange(self._urgent_seq, msg, encode_frame(self._urgent_seq, msg), now_s, timeout_s,
                          self._rto_min_s, urgent=True)
            self._urgent[msg.NAME] = ex
        else:
            ex.deadline_s = max(ex.deadline_s, now_s + timeout_s)
            ex.tries += 1
        self.stats.urgent_frames += 1
        # Always behind a delimiter: whatever half frame the line holds must not swallow it.
        self._queue(ex.frame, now_s, leading_delimiter=True)
        return ex

    def take_output(self) -> bytes:
        """The bytes to write to the port now, in order."""
        out = bytes(self._out)
        self._out.clear()
        return out

    @property
    def has_output(self) -> bool:
        return bool(self._out)

    def poll(self, now_s: float) -> None:
        """Retransmit what is due and end what is late (:class:`LinkTimeout`)."""
        for ex in self._exchanges():
            if ex.done:
                continue
            if now_s >= ex.deadline_s - 1e-9:
                ex.error = LinkTimeout(
                    f"no answer to {ex.request.NAME} within {ex.timeout_s:g} s ({ex.tries} tries)")
            elif now_s >= ex.next_send_s - 1e-9:
                ex.rto_s = min(ex.rto_s * 2, self._rto_max_s)
                ex.next_send_s = now_s + ex.rto_s
                ex.tries += 1
                self.stats.retransmits += 1
                if ex.urgent:
                    self.stats.urgent_frames += 1
                # A leading delimiter ends whatever garbage (or half frame) is already on the line,
                # so a retransmission is not lost with it; the firmware ignores empty frames.
                self._queue(ex.frame, now_s, leading_delimiter=True)

    def next_deadline_s(self) -> float | None:
        """When :meth:`poll` next has something to do (None: nothing in flight)."""
        times = [min(ex.next_send_s, ex.deadline_s) for ex in self._exchanges() if not ex.done]
        return min(times) if times else None

    def keepalive_due_s(self, period_s: float) -> float:
        """When a heartbeat is next due: ``period_s`` after the last frame sent (any frame resets the
        firmware's host timeout, so traffic of its own keeps it fed)."""
        return (self.last_sent_s if self.last_sent_s is not None else float("-inf")) + period_s

    def abandon(self, ex: Exchange) -> None:
        """The driver gives up on ``ex`` (its wait failed): no more retransmissions of it."""
        if not ex.done:
            ex.error = RequestAborted(f"{ex.request.NAME} abandoned by its caller")

    def fail(self, error: HtetroError) -> None:
        """The port failed: every exchange in flight ends with ``error``; later ones are refused."""
        self._failed = error
        for ex in self._exchanges():
            if not ex.done:
                ex.error = error

    # ---------------------------------------------------------------------------- receiving

    def receive(self, data: bytes, now_s: float) -> list[p.Message]:
        """Take bytes from the port; answers end their exchanges. Returns what the listeners get:
        reports (telemetry, heartbeats, events) and unsolicited hellos (re_seq 0: a boot)."""
        reports: list[p.Message] = []
        for seq, msg_id, payload in self._decoder.feed(data):
            msg = self._decode(msg_id, payload)
            if msg is None:
                continue
            self.stats.rx_frames += 1
            if self._rx_seq is not None:
                self.stats.rx_lost += (seq - self._rx_seq - 1) & 0xFF
            self._rx_seq = seq
            if msg.KIND != "reply" or (isinstance(msg, p.Hello) and msg.re_seq == 0):
                reports.append(msg)
            else:
                self._on_reply(msg, now_s)
        self.stats.rx_errors = self._decoder.errors + self._decode_errors
        return reports

    def unframed_text(self) -> str | None:
        return self._decoder.unframed_text()

    # ------------------------------------------------------------------------------ private

    def _exchanges(self) -> list[Exchange]:
        """Urgent first: an answer is matched to the urgent lane before the main one."""
        return [*self._urgent.values(), *([self._main] if self._main is not None else [])]

    def _check_not_failed(self) -> None:
        if self._failed is not None:
            raise self._failed

    def _queue(self, frame: bytes, now_s: float, *, leading_delimiter: bool) -> None:
        if leading_delimiter:
            self._out.append(DELIMITER)
        self._out += frame
        self.stats.tx_frames += 1
        self.last_sent_s = now_s

    def _decode(self, msg_id: int, payload: bytes) -> p.Message | None:
        try:
            return p.decode_payload(msg_id, payload)
        except p.ProtocolError:
            if msg_id != p.Hello.ID or len(payload) < 5:
                self._decode_errors += 1
                return None
            # A hello of another protocol version: its frozen prefix still says who it is, so the
            # caller can refuse it with a clear message instead of timing out.
            return p.Hello(re_seq=payload[0], protocol_hash=int.from_bytes(payload[1:5], "little"))

    def _on_reply(self, msg: p.Message, now_s: float) -> None:
        re_seq = getattr(msg, "re_seq", None)
        for ex in self._exchanges():
            if ex.done or re_seq != ex.seq:
                continue
            if reply_matches(ex.request, ex.seq, msg):
                ex.reply = msg
                if ex.tries == 1 and not ex.urgent:
                    self._update_rtt(now_s - ex.sent_at_s)
                return
            if not ex.urgent:
                self.stats.rx_mismatched += 1
        # Otherwise the answer to a retransmission we no longer wait for, or a stray reply.

    def _update_rtt(self, rtt: float) -> None:
        s = self.stats
        s.rtt_last_s = rtt
        s.rtt_min_s = rtt if s.rtt_min_s == 0 else min(s.rtt_min_s, rtt)
        if s.srtt_s == 0:
            s.srtt_s, self._rttvar_s = rtt, rtt / 2
        else:
            self._rttvar_s = 0.75 * self._rttvar_s + 0.25 * abs(s.srtt_s - rtt)
            s.srtt_s = 0.875 * s.srtt_s + 0.125 * rtt
