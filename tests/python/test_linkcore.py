"""The link core on its own: no port, no thread, no clock; time is a number the test passes in, so
retransmission timers, timeouts and the urgent lane's ordering are checked exactly."""

from __future__ import annotations

import pytest

from htetro import _protocol as p
from htetro.errors import LinkTimeout, OutOfRangeError, PortError
from htetro.linkcore import FrameDecoder, LinkCore, RequestAborted, encode_frame


def frames(data: bytes) -> list[tuple[int, int, bytes]]:
    return FrameDecoder().feed(data)


def ack(seq: int, msg: p.Message, fw_seq: int = 0) -> bytes:
    return encode_frame(fw_seq, p.Ack(re_seq=seq, msg_id=msg.ID))


def test_a_request_is_sent_then_retransmitted_on_its_timer_with_the_same_seq_until_answered() -> None:
    core = LinkCore(rto_min_s=0.1, rto_max_s=0.3, first_seq=7)
    msg = p.Stop()
    ex = core.start(msg, 0.0, timeout_s=2.0)
    first = frames(core.take_output())
    assert [(s, m) for s, m, _ in first] == [(7, p.Stop.ID)]
    assert core.next_deadline_s() == pytest.approx(0.1)
    core.poll(0.05)
    assert core.take_output() == b""  # not due yet
    core.poll(0.1)
    assert [s for s, _, _ in frames(core.take_output())] == [7]
    assert core.next_deadline_s() == pytest.approx(0.3)  # doubled
    core.poll(0.3)
    assert core.next_deadline_s() == pytest.approx(0.6)  # capped at rto_max_s: 0.3 + 0.3
    core.poll(0.6)
    assert core.stats.retransmits == 3
    assert not ex.done
    core.receive(ack(7, msg), 0.65)
    assert ex.done and isinstance(ex.result(), p.Ack)
    assert core.stats.rtt_last_s == 0.0  # Karn: a retried exchange does not time the link


def test_the_first_answer_times_the_round_trip_and_sets_the_timer() -> None:
    core = LinkCore(rto_min_s=0.01, first_seq=1)
    ex = core.start(p.HostHeartbeat(), 1.0, timeout_s=2.0)
    core.take_output()
    core.receive(ack(1, p.HostHeartbeat()), 1.04)
    assert ex.result().NAME == "ack"
    assert core.stats.rtt_last_s == pytest.approx(0.04)
    assert core.rto_s == pytest.approx(0.04 + 4 * 0.02)


def test_no_answer_ends_in_link_timeout_at_the_deadline() -> None:
    core = LinkCore(rto_min_s=0.5, first_seq=1)
    ex = core.start(p.ParamSave(), 0.0, timeout_s=1.2)
    for t in (0.5, 1.0, 1.2):
        core.poll(t)
    assert ex.done
    with pytest.raises(LinkTimeout, match=r"param_save within 1.2 s \(2 tries\)"):
        ex.result()
    assert core.next_deadline_s() is None


def test_a_nack_ends_the_exchange_with_the_reasons_error_and_a_stray_answer_is_ignored() -> None:
    core = LinkCore(first_seq=9)
    msg = p.ParamSet(index=3, value=99.0)
    ex = core.start(msg, 0.0, 2.0)
    core.receive(ack(8, msg), 0.01)  # an answer to an older seq
    core.receive(encode_frame(0, p.ParamValue(re_seq=9, index=4)), 0.01)  # another parameter
    assert not ex.done and core.stats.rx_mismatched == 1
    core.receive(encode_frame(0, p.Nack(re_seq=9, msg_id=msg.ID, reason=p.NackReason.OUT_OF_RANGE)), 0.02)
    with pytest.raises(OutOfRangeError):
        ex.result()


def test_reports_and_boot_hellos_go_to_the_caller_and_lost_frames_are_counted() -> None:
    core = LinkCore(first_seq=1)
    data = (encode_frame(3, p.Heartbeat(state=1)) + encode_frame(6, p.Hello(re_seq=0))
            + encode_frame(7, p.Ack(re_seq=200, msg_id=21)))
    reports = core.receive(data, 0.0)
    assert [m.NAME for m in reports] == ["heartbeat", "hello"]  # a stray ack is nobody's
    assert core.stats.rx_lost == 2


def test_one_main_request_at_a_time() -> None:
    core = LinkCore(first_seq=1)
    core.start(p.Stop(), 0.0, 2.0)
    with pytest.raises(RuntimeError, match="in flight"):
        core.start(p.HostHeartbeat(), 0.0, 2.0)


def test_the_urgent_estop_aborts_the_request_in_flight_and_nothing_of_it_follows_on_the_wire() -> None:
    core = LinkCore(rto_min_s=0.05, first_seq=40)
    save = core.start(p.ParamSave(), 0.0, timeout_s=2.0)
    core.poll(0.05)  # one retransmission queued, not yet written
    urgent = core.start_urgent(p.EstopUrgent(), 0.06, timeout_s=2.0)
    assert save.done
    with pytest.raises(RequestAborted, match="e-stop"):
        save.result()
    for t in (0.2, 0.5, 1.0):
        core.poll(t)  # the urgent frame is retransmitted, the aborted request never again
    sent = frames(core.take_output())
    ids = [m for _, m, _ in sent]
    assert ids[:3] == [p.ParamSave.ID, p.ParamSave.ID, p.EstopUrgent.ID]
    assert set(ids[3:]) == {p.EstopUrgent.ID}
    # Its own sequence: the main lane's count is not moved, so the firmware's window is not either.
    assert {s for s, m, _ in sent if m == p.EstopUrgent.ID} == {urgent.seq}
    core.receive(ack(urgent.seq, p.EstopUrgent()), 1.1)
    assert urgent.result().NAME == "ack"
    nxt = core.start(p.HostHeartbeat(), 1.2, 2.0)
    assert nxt.seq == 41


def test_an_urgent_ack_never_answers_a_main_request_and_a_second_estop_shares_the_first() -> None:
    core = LinkCore(first_seq=5)
    urgent = core.start_urgent(p.EstopUrgent(), 0.0, 2.0)
    again = core.start_urgent(p.EstopUrgent(), 0.01, 2.0)
    assert again is urgent
    assert [m for _, m, _ in frames(core.take_output())] == [p.EstopUrgent.ID] * 2
    core.receive(ack(urgent.seq, p.EstopUrgent()), 0.02)
    main = core.start(p.Estop(), 0.03, 2.0)
    core.receive(ack(main.seq, p.EstopUrgent()), 0.04)  # right seq, wrong message id
    assert not main.done


def test_a_failed_port_ends_every_exchange_and_refuses_new_ones() -> None:
    core = LinkCore(first_seq=1)
    ex = core.start(p.Stop(), 0.0, 2.0)
    core.fail(PortError("gone"))
    with pytest.raises(PortError, match="gone"):
        ex.result()
    with pytest.raises(PortError):
        core.start(p.Stop(), 0.0, 2.0)


def test_the_keepalive_is_due_a_period_after_the_last_frame_sent() -> None:
    core = LinkCore(first_seq=1)
    assert core.keepalive_due_s(0.2) == float("-inf")
    core.start(p.SetShape(), 3.0, 2.0)
    assert core.keepalive_due_s(0.2) == pytest.approx(3.2)


def test_an_urgent_stop_and_an_urgent_estop_run_side_by_side() -> None:
    core = LinkCore(first_seq=1)
    stop = core.start_urgent(p.StopUrgent(), 0.0, 2.0)
    estop = core.start_urgent(p.EstopUrgent(), 0.001, 2.0)
    assert stop is not estop and stop.seq != estop.seq
    core.receive(ack(estop.seq, p.EstopUrgent()) + ack(stop.seq, p.StopUrgent()), 0.01)
    assert stop.result().NAME == estop.result().NAME == "ack"
