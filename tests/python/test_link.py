"""The host link's retransmission, matching of answers, nacks, timeouts and threading, against a
scripted peer (the real firmware link is exercised in test_robot_e2e.py)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest

from htetro import _protocol as p
from htetro._link import FrameDecoder, Link, encode_frame
from htetro.errors import CollisionError, LinkTimeout, NackError, PortError


class ScriptedPort:
    """pyserial-like; every frame the host writes goes to ``respond``, which may answer with bytes."""

    def __init__(self, respond: Callable[[int, int, bytes], bytes | None]) -> None:
        self.timeout = 0.02
        self._respond = respond
        self._rx = bytearray()
        self._cond = threading.Condition()
        self._decoder = FrameDecoder()
        self.received: list[tuple[int, int, bytes]] = []
        self.closed = False

    @property
    def in_waiting(self) -> int:
        with self._cond:
            return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        with self._cond:
            if not self._rx:
                self._cond.wait(self.timeout)
            if self.closed:
                raise OSError("port closed")
            out = bytes(self._rx[:size])
            del self._rx[:size]
            return out

    def write(self, data: bytes) -> int:
        for frame in self._decoder.feed(data):
            self.received.append(frame)
            answer = self._respond(*frame)
            if answer:
                self.inject(answer)
        return len(data)

    def inject(self, data: bytes) -> None:
        with self._cond:
            self._rx += data
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


class Peer:
    """A minimal firmware stand-in: acks everything, numbering its own frames."""

    def __init__(self) -> None:
        self.tx_seq = 0

    def frame(self, msg: p.Message) -> bytes:
        out = encode_frame(self.tx_seq, msg)
        self.tx_seq = (self.tx_seq + 1) & 0xFF
        return out

    def ack(self, seq: int, msg_id: int) -> bytes:
        return self.frame(p.Ack(re_seq=seq, msg_id=msg_id))


def test_request_returns_the_matching_answer_and_measures_rtt() -> None:
    peer = Peer()
    port = ScriptedPort(lambda seq, mid, _pl: peer.ack(seq, mid))
    link = Link(port)
    try:
        reply = link.request(p.Stop())
        assert isinstance(reply, p.Ack) and reply.msg_id == p.MsgId.STOP
        assert link.stats.retransmits == 0
        assert link.stats.rtt_last_s > 0
    finally:
        link.close()


def test_lost_answers_are_retransmitted_with_the_same_sequence_number() -> None:
    peer = Peer()
    calls: list[int] = []

    def respond(seq: int, mid: int, _pl: bytes) -> bytes | None:
        calls.append(seq)
        return peer.ack(seq, mid) if len(calls) >= 3 else None  # the first two answers are lost

    link = Link(ScriptedPort(respond), rto_min_s=0.01)
    try:
        link.request(p.Estop(), timeout_s=2.0)
        assert len(calls) == 3 and len(set(calls)) == 1
        assert link.stats.retransmits == 2
    finally:
        link.close()


def test_an_answer_to_an_older_sequence_number_is_not_taken_for_this_one() -> None:
    peer = Peer()
    seen: list[int] = []

    def respond(seq: int, mid: int, _pl: bytes) -> bytes | None:
        seen.append(seq)
        stale = peer.ack((seq - 1) & 0xFF, mid)  # a late ack of the previous command first
        return stale + (peer.ack(seq, mid) if len(seen) > 1 else b"")

    link = Link(ScriptedPort(respond), rto_min_s=0.01)
    try:
        link.request(p.Stop())
        assert len(seen) == 2  # the stale ack did not end the wait
    finally:
        link.close()


def test_a_nack_raises_the_specific_error_with_the_reason() -> None:
    peer = Peer()
    port = ScriptedPort(lambda seq, mid, _pl: peer.frame(
        p.Nack(re_seq=seq, msg_id=mid, reason=p.NackReason.COLLISION)))
    link = Link(port)
    try:
        with pytest.raises(CollisionError) as info:
            link.request(p.SetShape(theta_rad=(3.0, 3.0, 3.0)))
        assert info.value.reason == p.NackReason.COLLISION
        assert "COLLISION" in str(info.value) and "overlap" in str(info.value)
        assert isinstance(info.value, NackError)
    finally:
        link.close()


def test_silence_raises_link_timeout_after_retries() -> None:
    link = Link(ScriptedPort(lambda *_: None), rto_min_s=0.01)
    try:
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout):
            link.request(p.Stop(), timeout_s=0.3)
        assert 0.25 < time.monotonic() - t0 < 1.5
        assert link.stats.retransmits >= 2
    finally:
        link.close()


def test_reports_reach_listeners_and_lost_firmware_frames_are_counted() -> None:
    peer = Peer()
    port = ScriptedPort(lambda *_: None)
    link = Link(port)
    got: list[p.Message] = []
    link.add_listener(got.append)
    try:
        port.inject(peer.frame(p.Heartbeat(state=1)))
        peer.tx_seq += 2  # two frames lost on the wire
        port.inject(peer.frame(p.Event(code=p.EventCode.SETTLED)))
        port.inject(b"\x42\x42garbage\x00")
        deadline = time.monotonic() + 2
        while len(got) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [type(m) for m in got] == [p.Heartbeat, p.Event]
        assert link.stats.rx_lost == 2
        assert link.stats.rx_errors == 1
    finally:
        link.close()


def test_requests_from_many_threads_are_serialised_and_all_answered() -> None:
    peer = Peer()
    lock = threading.Lock()

    def respond(seq: int, mid: int, _pl: bytes) -> bytes:
        with lock:
            return peer.ack(seq, mid)

    port = ScriptedPort(respond)
    link = Link(port)
    errors: list[BaseException] = []

    def worker() -> None:
        try:
            for _ in range(20):
                link.request(p.HostHeartbeat())
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=worker) for _ in range(4)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        assert not errors
        assert len(port.received) == 80
        assert link.stats.retransmits == 0
    finally:
        link.close()


def test_a_dead_port_raises_port_error() -> None:
    port = ScriptedPort(lambda *_: None)
    link = Link(port)
    port.close()
    time.sleep(0.1)
    with pytest.raises(PortError):
        link.request(p.Stop(), timeout_s=0.5)
    link.close()


def _bytewise_frames(decoder_errors: list[int], data: bytes) -> list[tuple[int, int, bytes]]:
    """The frame splitter written byte by byte (what FrameDecoder.feed does in runs)."""
    from htetro._link import DELIMITER, MAX_ENCODED, FrameError, decode_frame

    frames, buf, discarding = [], bytearray(), False
    for byte in data:
        if byte == DELIMITER:
            if discarding:
                discarding = False
            elif buf:
                try:
                    frames.append(decode_frame(bytes(buf)))
                except FrameError:
                    decoder_errors[0] += 1
            buf.clear()
        elif not discarding:
            if len(buf) >= MAX_ENCODED:
                decoder_errors[0] += 1
                discarding = True
                buf.clear()
            else:
                buf.append(byte)
    return frames


def test_frame_decoder_in_runs_matches_byte_by_byte_on_any_stream():
    import random

    from htetro._link import MAX_ENCODED, FrameDecoder

    rnd = random.Random(7)
    good = encode_frame(3, p.HostHeartbeat())
    for _ in range(300):
        junk = bytes(rnd.randrange(1, 256) for _ in range(rnd.choice([3, MAX_ENCODED + 5])))
        parts = [rnd.choice([good, junk, b"\x00", good[:-1]]) for _ in range(rnd.randrange(1, 6))]
        stream = b"".join(parts)
        errors = [0]
        want = _bytewise_frames(errors, stream)
        dec = FrameDecoder()
        cut = sorted(rnd.randrange(0, len(stream) + 1) for _ in range(3))
        got = []
        for a, b in zip([0, *cut], [*cut, len(stream)], strict=True):
            got += dec.feed(stream[a:b])
        assert got == want and dec.errors == errors[0]


# ---- issue 9 item 3: a reply is matched by seq, type and msg_id; seq 0 is never the host's ----


def test_a_reply_of_another_type_with_the_same_seq_is_not_the_answer() -> None:
    peer = Peer()

    def respond(seq: int, mid: int, _pl: bytes) -> bytes | None:
        wrong = peer.ack(seq, mid)  # an ack where a param_value is due
        right = peer.frame(p.ParamValue(re_seq=seq, index=4, type=p.ParamType.FLOAT, value=1.5))
        return wrong + right

    link = Link(ScriptedPort(respond))
    try:
        reply = link.request(p.ParamGet(index=4))
        assert isinstance(reply, p.ParamValue) and reply.value == 1.5
        assert link.stats.rx_mismatched == 1
    finally:
        link.close()


def test_an_ack_for_another_command_is_not_this_commands_answer() -> None:
    peer = Peer()

    def respond(seq: int, mid: int, _pl: bytes) -> bytes | None:
        return peer.ack(seq, p.MsgId.ESTOP) + peer.ack(seq, mid)  # first an ack naming e-stop

    link = Link(ScriptedPort(respond))
    try:
        reply = link.request(p.SetMotion(v_m_s=0.01, phi_rad=0.0, omega_rad_s=0.0))
        assert isinstance(reply, p.Ack) and reply.msg_id == p.MsgId.SET_MOTION
    finally:
        link.close()


def test_a_param_reply_for_another_index_is_not_the_answer() -> None:
    peer = Peer()

    def respond(seq: int, mid: int, _pl: bytes) -> bytes | None:
        other = peer.frame(p.ParamValue(re_seq=seq, index=5, type=p.ParamType.FLOAT, value=9.0))
        return other + peer.frame(p.ParamValue(re_seq=seq, index=4, type=p.ParamType.FLOAT, value=1.0))

    link = Link(ScriptedPort(respond))
    try:
        reply = link.request(p.ParamGet(index=4))
        assert isinstance(reply, p.ParamValue) and reply.index == 4
    finally:
        link.close()


def test_host_requests_never_use_seq_0() -> None:
    peer = Peer()
    port = ScriptedPort(lambda seq, mid, _pl: peer.ack(seq, mid))
    link = Link(port)
    try:
        for _ in range(600):  # more than two turns of the 8-bit counter
            link.request(p.HostHeartbeat())
        seqs = [seq for seq, _mid, _pl in port.received]
        assert len(seqs) == 600 and 0 not in seqs
        assert set(seqs) == set(range(1, 256))
    finally:
        link.close()


def test_only_an_unsolicited_hello_reaches_the_listeners() -> None:
    peer = Peer()
    heard: list[p.Message] = []
    port = ScriptedPort(lambda seq, _mid, _pl: peer.frame(p.Hello(re_seq=seq, protocol_hash=p.PROTOCOL_HASH)))
    link = Link(port)
    link.add_listener(heard.append)
    try:
        reply = link.request(p.HelloReq(protocol_hash=p.PROTOCOL_HASH))
        assert isinstance(reply, p.Hello) and reply.re_seq != 0
        port.inject(peer.frame(p.Hello(re_seq=0, protocol_hash=p.PROTOCOL_HASH)))  # a boot
        deadline = time.monotonic() + 2.0
        while not heard and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [getattr(m, "re_seq", None) for m in heard] == [0]
    finally:
        link.close()


# ---- issue 9 item 4: a port that dies mid-request raises PortError ----


def test_a_port_that_dies_mid_request_raises_port_error() -> None:
    holder: dict[str, ScriptedPort] = {}

    def die(*_: object) -> None:
        holder["port"].close()  # the cable is pulled while the request is on the wire

    port = ScriptedPort(die)
    holder["port"] = port
    link = Link(port)
    try:
        t0 = time.monotonic()
        with pytest.raises(PortError):
            link.request(p.Stop(), timeout_s=5.0)
        assert time.monotonic() - t0 < 2.0  # at once, not after the timeout
    finally:
        link.close()
