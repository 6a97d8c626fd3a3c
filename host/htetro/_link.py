"""Host side of the link: COBS framing, length byte and CRC-16/GENIBUS, sequence numbers, retransmission of
unanswered commands, and a background reader thread that hands reports to listeners.

Wire format: ``COBS(length, seq, msg_id, payload..., crc_hi, crc_lo) 0x00`` (protocol/README.md).
"""

from __future__ import annotations

import binascii
import contextlib
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from . import _protocol as p
from .errors import LinkTimeout, PortError, nack_error

DELIMITER = 0
MAX_ENCODED = p.encoded_frame_bytes(p.MAX_PAYLOAD) - 1  # without the delimiter
FRAME_OVERHEAD = p.encoded_frame_bytes(0)  # bytes a frame adds: COBS, length, seq, id, CRC, 0x00


class FrameError(ValueError):
    """Bytes between two delimiters that are not a valid frame."""


class SerialLike(Protocol):
    """What the link needs of a port: pyserial's Serial, a URL handler, or the simulated robot."""

    timeout: float | None

    def read(self, size: int = 1) -> bytes: ...
    def write(self, data: bytes) -> int | None: ...
    def close(self) -> None: ...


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


Listener = Callable[[p.Message], None]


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


class _Pending:
    def __init__(self, seq: int, request: p.Message) -> None:
        self.seq = seq
        self.request = request
        self.event = threading.Event()
        self.reply: p.Message | None = None


class Link:
    """One session over one port. ``request`` is thread-safe and waits for the answer.

    Commands are sent one at a time (stop-and-wait): a command is retransmitted with the same sequence
    number until its answer arrives, with a timer that starts at ``rto_min_s`` above the smoothed
    round-trip time and doubles on each retry (Karn's rule: retried exchanges do not update the RTT).
    """

    def __init__(self, port: SerialLike, *, rto_min_s: float = 0.025, rto_max_s: float = 1.0) -> None:
        self._port = port
        self._decoder = FrameDecoder()
        self._listeners: list[Listener] = []
        self._listeners_lock = threading.Lock()
        self._request_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._pending: _Pending | None = None
        self._seq = random.randint(1, 255)  # 0 is never used: the boot hello carries re_seq 0
        self._rx_seq: int | None = None
        self._rto_min_s = rto_min_s
        self._rto_max_s = rto_max_s
        self._rttvar_s = 0.0
        self.stats = LinkStats()
        self._closed = threading.Event()
        self._error: BaseException | None = None
        self._decode_errors = 0
        self.listener_error: BaseException | None = None
        self._thread = threading.Thread(target=self._reader, name="htetro-link-reader", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------------------------ public

    def add_listener(self, fn: Listener) -> None:
        with self._listeners_lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Listener) -> None:
        with self._listeners_lock, contextlib.suppress(ValueError):
            self._listeners.remove(fn)

    def send_raw(self, data: bytes) -> None:
        with self._write_lock:
            try:
                self._port.write(data)
            except Exception as exc:  # pyserial raises SerialException, sockets OSError
                raise PortError(f"write failed: {exc}") from exc

    def request(self, msg: p.Message, *, timeout_s: float = 2.0) -> p.Message:
        """Send a command or query and return its answer (ack, param_value, hello...).

        Raises the NackError subclass for the firmware's reason, or LinkTimeout.
        """
        with self._request_lock:
            self.check_alive()
            self._seq = self._seq % 255 + 1  # 1..255, never 0
            pending = _Pending(self._seq, msg)
            frame = encode_frame(self._seq, msg)
            self._pending = pending
            try:
                reply = self._exchange(pending, frame, msg, timeout_s)
            finally:
                self._pending = None
        if isinstance(reply, p.Nack):
            raise nack_error(msg.NAME, reply.reason, reply.detail)
        return reply

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(Exception):
            self._port.close()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    @property
    def rto_s(self) -> float:
        return min(self._rto_max_s, max(self._rto_min_s, self.stats.srtt_s + 4 * self._rttvar_s))

    # ----------------------------------------------------------------------------------- private

    def _exchange(self, pending: _Pending, frame: bytes, msg: p.Message, timeout_s: float) -> p.Message:
        deadline = time.monotonic() + timeout_s
        rto = self.rto_s
        tries = 0
        while True:
            sent_at = time.monotonic()
            # A leading delimiter ends whatever garbage (or half frame) is already on the line, so a
            # first frame or a retransmission is not lost with it; the firmware ignores empty frames.
            self.send_raw(b"\x00" + frame if tries > 0 or self.stats.tx_frames == 0 else frame)
            self.stats.tx_frames += 1
            tries += 1
            remaining = deadline - sent_at
            if remaining <= 0:
                break
            if pending.event.wait(min(rto, remaining)):
                reply = pending.reply
                if reply is None:  # woken by the reader because the port failed
                    self.check_alive()
                    raise PortError(f"the port failed while waiting for the answer to {msg.NAME}")
                if tries == 1:
                    self._update_rtt(time.monotonic() - sent_at)
                return reply
            self.check_alive()
            if time.monotonic() >= deadline:
                break
            self.stats.retransmits += 1
            rto = min(rto * 2, self._rto_max_s)
        raise LinkTimeout(f"no answer to {msg.NAME} within {timeout_s:g} s ({tries} tries)")

    def _update_rtt(self, rtt: float) -> None:
        s = self.stats
        s.rtt_last_s = rtt
        s.rtt_min_s = rtt if s.rtt_min_s == 0 else min(s.rtt_min_s, rtt)
        if s.srtt_s == 0:
            s.srtt_s, self._rttvar_s = rtt, rtt / 2
        else:
            self._rttvar_s = 0.75 * self._rttvar_s + 0.25 * abs(s.srtt_s - rtt)
            s.srtt_s = 0.875 * s.srtt_s + 0.125 * rtt

    def check_alive(self) -> None:
        """Raise PortError if the port failed or the link was closed."""
        if self._error is not None:
            raise PortError(f"port failed: {self._error}")
        if self._closed.is_set():
            raise PortError("link closed")

    def _reader(self) -> None:
        while not self._closed.is_set():
            try:
                waiting = getattr(self._port, "in_waiting", 0)
                data = self._port.read(max(1, min(int(waiting), 4096)))
            except Exception as exc:
                if not self._closed.is_set():
                    said = self._decoder.unframed_text()
                    self._error = exc if said is None else PortError(f"{exc} (the far end said: {said})")
                    pending = self._pending
                    if pending is not None:
                        pending.event.set()
                return
            if not data:
                continue
            for seq, msg_id, payload in self._decoder.feed(data):
                self._on_frame(seq, msg_id, payload)
            self.stats.rx_errors = self._decoder.errors + self._decode_errors

    def _on_frame(self, seq: int, msg_id: int, payload: bytes) -> None:
        try:
            msg = p.decode_payload(msg_id, payload)
        except p.ProtocolError:
            if msg_id != p.Hello.ID or len(payload) < 5:
                self._decode_errors += 1
                return
            # A hello of another protocol version: its frozen prefix still says who it is, so the
            # caller can refuse it with a clear message instead of timing out.
            msg = p.Hello(re_seq=payload[0], protocol_hash=int.from_bytes(payload[1:5], "little"))
        self.stats.rx_frames += 1
        if self._rx_seq is not None:
            self.stats.rx_lost += (seq - self._rx_seq - 1) & 0xFF
        self._rx_seq = seq
        if msg.KIND == "reply":
            pending = self._pending
            awaited = pending is not None and not pending.event.is_set()
            if pending is not None and awaited and getattr(msg, "re_seq", None) == pending.seq:
                if reply_matches(pending.request, pending.seq, msg):
                    pending.reply = msg
                    pending.event.set()
                    return
                self.stats.rx_mismatched += 1
            if not (isinstance(msg, p.Hello) and msg.re_seq == 0):
                return  # the answer to a retransmission we no longer wait for, or a stray reply
            # re_seq 0 is never one of ours: an unsolicited hello, the firmware (re)booted.
        with self._listeners_lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(msg)
            except Exception as exc:  # a listener's bug must not kill the reader
                self.listener_error = exc


def open_port(url: str, *, baudrate: int) -> SerialLike:
    """Open a pyserial URL or a device path (exclusively for a real device)."""
    import serial

    real = "://" not in url
    try:
        opts: dict[str, Any] = {"baudrate": baudrate, "timeout": 0.05}
        if real:
            opts["exclusive"] = True
        port = serial.serial_for_url(url, **opts)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise PortError(f"cannot open {url}: {exc}") from exc
    return port  # type: ignore[no-any-return]
