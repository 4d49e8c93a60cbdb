"""A mode change that checks its answer, without stopping the stream of setpoints.

``MAV_CMD_DO_SET_MODE`` is answered by ``COMMAND_ACK``. PX4 answers TEMPORARILY_REJECTED when the
mode cannot run now (OFFBOARD without a valid local position estimate, or with no setpoint within
``COM_OF_LOSS_T``) and says why in a STATUSTEXT; DENIED, FAILED or UNSUPPORTED are final. The
loop keeps ticking (a blocking wait would starve the autopilot of setpoints), so the request is
a small state machine polled once a tick: sent, re-sent after ``retry_s`` without an answer or
after a temporary rejection, at most ``tries`` times, then given up with the reason.
"""

from __future__ import annotations

from collections.abc import Callable

from orchardnav.deploy.link import MavLink, mav

PENDING, ACCEPTED, FAILED = "pending", "accepted", "failed"
"""`ModeRequest.status` values."""

RESULT_NAMES = {mav.MAV_RESULT_ACCEPTED: "ACCEPTED",
                mav.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
                mav.MAV_RESULT_DENIED: "DENIED", mav.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
                mav.MAV_RESULT_FAILED: "FAILED", mav.MAV_RESULT_IN_PROGRESS: "IN_PROGRESS"}
"""``MAV_RESULT`` names, for messages."""


class ModeRequest:
    """Ask for one mode over ``link``; `poll` each tick until `status` is not `PENDING`.

    Args:
        link: to the autopilot.
        mode: the mode's name, for messages.
        params: ``MAV_CMD_DO_SET_MODE``'s param1–3 (`Autopilot.set_mode_params`).
        now: the time of the first send, s (``time.monotonic``).
        tries: sends at most.
        retry_s: wait this long for an answer (or after a temporary rejection) before sending
            again, s.
        event: where each answer goes.
    """

    def __init__(self, link: MavLink, mode: str, params: tuple[float, float, float], now: float,
                 tries: int = 5, retry_s: float = 1.0, event: Callable[[str], None] = lambda _: None) -> None:
        if tries < 1 or not retry_s > 0:
            raise ValueError(f"tries must be ≥ 1 and retry_s > 0, got {tries}, {retry_s}")
        self.link, self.mode, self.params = link, mode, params
        self.tries, self.retry_s, self.event = tries, retry_s, event
        self.status = PENDING
        self.reason = ""
        """Why it failed (the last answer and the vehicle's STATUSTEXT), else empty."""
        self.sent = 0
        self._sent_at = -float("inf")
        self._send(now)

    def _send(self, now: float) -> None:
        self.link.command(mav.MAV_CMD_DO_SET_MODE, *self.params)
        self.sent += 1
        self._sent_at = now

    def _why(self) -> str:
        """The vehicle's newest STATUSTEXT since the last send, quoted, if any."""
        text = self.link.telemetry.status_text(since=self._sent_at)
        return f' ("{text}")' if text else ""

    def poll(self, now: float) -> str:
        """Read the answer (the link polled already this tick), re-send when due; the status."""
        if self.status != PENDING:
            return self.status
        ack = self.link.telemetry.acks.get(mav.MAV_CMD_DO_SET_MODE)
        answered = ack is not None and ack[1] >= self._sent_at and ack[0] != mav.MAV_RESULT_IN_PROGRESS
        if answered and ack[0] == mav.MAV_RESULT_ACCEPTED:
            self.status = ACCEPTED
            self.event(f"{self.mode} accepted")
            return self.status
        if answered and ack[0] != mav.MAV_RESULT_TEMPORARILY_REJECTED:
            return self._fail(f"{self.mode} refused: {RESULT_NAMES.get(ack[0], ack[0])}{self._why()}")
        if now - self._sent_at < self.retry_s:
            return self.status
        what = (f"{RESULT_NAMES[ack[0]]}{self._why()}" if answered else
                f"no COMMAND_ACK in {self.retry_s:g} s")
        if self.sent >= self.tries:
            return self._fail(f"{self.mode} not granted after {self.sent} tries: {what}")
        self.event(f"{self.mode}: {what}; asking again ({self.sent + 1}/{self.tries})")
        self._send(now)
        return self.status

    def _fail(self, reason: str) -> str:
        self.status, self.reason = FAILED, reason
        self.event(reason)
        return self.status
