"""`ModeRequest` against a scripted autopilot: PX4's COMMAND_ACK answers to DO_SET_MODE."""

from __future__ import annotations

from types import SimpleNamespace

from orchardnav.deploy.link import Telemetry, mav
from orchardnav.deploy.mode_request import ACCEPTED, FAILED, PENDING, ModeRequest

PARAMS = (1.0, 6.0, 0.0)


class FakeLink:
    """Records sends; the test writes the answers into its telemetry."""

    def __init__(self) -> None:
        self.telemetry = Telemetry()
        self.sent: list[tuple[int, tuple[float, ...]]] = []

    def command(self, command: int, *params: float) -> None:
        self.sent.append((command, params))

    def answer(self, result: int, at: float, text: str | None = None) -> None:
        self.telemetry.acks[mav.MAV_CMD_DO_SET_MODE] = (result, at)
        if text is not None:
            self.telemetry.messages["STATUSTEXT"] = SimpleNamespace(text=text)
            self.telemetry.times["STATUSTEXT"] = at


def test_accepted_is_done():
    link = FakeLink()
    r = ModeRequest(link, "OFFBOARD", PARAMS, now=0.0)
    assert r.poll(0.03) == PENDING
    link.answer(mav.MAV_RESULT_ACCEPTED, 0.05)
    assert r.poll(0.06) == ACCEPTED and len(link.sent) == 1
    assert link.sent[0] == (mav.MAV_CMD_DO_SET_MODE, PARAMS)


def test_temporarily_rejected_is_asked_again_and_its_reason_reported():
    """PX4 answers TEMPORARILY_REJECTED when offboard cannot run (no valid local position)."""
    link, events = FakeLink(), []
    r = ModeRequest(link, "OFFBOARD", PARAMS, now=0.0, tries=3, retry_s=1.0, event=events.append)
    link.answer(mav.MAV_RESULT_TEMPORARILY_REJECTED, 0.05, "no local position")
    assert r.poll(0.5) == PENDING and len(link.sent) == 1  # waits retry_s before asking again
    assert r.poll(1.0) == PENDING and len(link.sent) == 2
    assert "TEMPORARILY_REJECTED" in events[-1] and "no local position" in events[-1]
    link.answer(mav.MAV_RESULT_TEMPORARILY_REJECTED, 1.05)
    r.poll(2.0)
    link.answer(mav.MAV_RESULT_TEMPORARILY_REJECTED, 2.05)
    assert r.poll(3.0) == FAILED and len(link.sent) == 3
    assert "not granted after 3 tries" in r.reason and "TEMPORARILY_REJECTED" in r.reason


def test_denied_is_final_and_an_old_answer_is_not_this_ones():
    link = FakeLink()
    link.answer(mav.MAV_RESULT_ACCEPTED, -5.0)  # an answer to an earlier request
    r = ModeRequest(link, "OFFBOARD", PARAMS, now=0.0)
    assert r.poll(0.1) == PENDING
    link.answer(mav.MAV_RESULT_DENIED, 0.2)
    assert r.poll(0.3) == FAILED and "DENIED" in r.reason and len(link.sent) == 1


def test_no_answer_is_sent_again_then_given_up():
    link = FakeLink()
    r = ModeRequest(link, "GUIDED", PARAMS, now=0.0, tries=2, retry_s=0.5)
    assert r.poll(0.6) == PENDING and len(link.sent) == 2
    assert r.poll(1.2) == FAILED and "no COMMAND_ACK" in r.reason
