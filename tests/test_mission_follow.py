"""`swarm mission start --wait` and `status --wait` always end, and say how."""

import io

from swarm_cli.mission import follow


class _Client:
    """A stand-in for the API client: the mission's rows, one per poll."""

    def __init__(self, rows):
        self.rows, self.calls = list(rows), 0

    def mission(self, mission_id):
        self.calls += 1
        return self.rows[min(self.calls, len(self.rows)) - 1]


def _row(state, reason=""):
    return {"id": "m1", "state": state, "reason": reason, "progress": {}}


def test_a_failed_mission_ends_the_wait_with_its_reason():
    out = io.StringIO()
    why = "no vehicle is left in the swarm: 1: GCS Failsafe: Land"
    m = follow(_Client([_row("flying"), _row("failed", why)]), "m1", out=out)
    assert m["state"] == "failed"
    assert out.getvalue().splitlines()[-1] == f"m1  failed: {why}"


def test_a_wait_that_gives_up_says_the_mission_goes_on():
    out = io.StringIO()
    client = _Client([_row("flying")])
    m = follow(client, "m1", timeout_s=0.0, out=out)
    assert m["state"] == "flying"
    assert client.calls == 1
    last = out.getvalue().splitlines()[-1]
    assert "still flying after 0 s" in last
    assert "swarm mission abort m1" in last
