"""The acknowledgement timeout in the lockstep co-simulation: the board answers each P line after simulating its
control period, so its answer is one period late in its own (simulated) time whatever the wall clock does; a
plant that takes longer than the acknowledgement timeout of wall time to simulate a period (a loaded machine)
must not lose the link, while a simulator that stalls is still caught (after LinkSettings.lockstep_stall_s)."""

from __future__ import annotations

import json
import time

import pytest

from cauto_opt.drive.serial_link import LOCKSTEP_STALL_S, AckTimeout, LinkSettings, ServoLink
from cauto_opt.errors import InputError


def _rest_plan(tmp_path, seconds=0.8):
    rows = "".join(f"{0.01 * k:.6f},97.38,97.38,97.38,97.38\n" for k in range(int(seconds * 100)))
    p = tmp_path / "rest.csv"
    p.write_text("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n" + rows)
    return str(p)


def test_a_slow_lockstep_period_does_not_lose_the_link(tmp_path, capsys, monkeypatch):
    """One control period whose plant takes 0.35 s of wall time to simulate (longer than the default 0.2 s
    acknowledgement timeout, shorter than the board's own 0.5 s watchdog): the stream completes with every line
    acknowledged and every sample recorded (before, the host declared the link lost at that line)."""
    pytest.importorskip("mujoco")
    from cauto_opt.cli.main import main
    from cauto_opt.cosim import plant as plant_module

    call = plant_module.TwinPlant.__call__
    slowed = []

    def slow_call(self, t_s, pulses_us):
        if pulses_us is not None and t_s > 0.5 and not slowed:
            slowed.append(t_s)
            time.sleep(0.35)
        return call(self, t_s, pulses_us)

    monkeypatch.setattr(plant_module.TwinPlant, "__call__", slow_call)
    rec = tmp_path / "r.csv"
    rc = main(["stream", "--port", "sim", "--sim", "python", "--plan", _rest_plan(tmp_path), "--record", str(rec),
               "--no-realtime", "--still-s", "0.2", "--report-json"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert slowed, "the slow period was not simulated"
    assert rc == 0 and out["link_status"] == "completed", out.get("link_status")
    assert out["record"]["rows"] >= 80


class _SilentPort:
    """A port that accepts writes and never answers."""

    timeout = 0.1
    in_waiting = 0

    def write(self, data):
        return len(data)

    def read(self, n):
        time.sleep(min(self.timeout or 0.0, 0.05))
        return b""

    def reset_input_buffer(self):
        pass

    def close(self):
        pass


def test_lockstep_wait_is_the_stall_limit_and_a_stall_is_still_caught():
    """In lockstep the wall-clock wait is the stall limit (not the acknowledgement timeout) and its silence names
    the stalled simulator; outside lockstep the timeout is as set."""
    assert LinkSettings().ack_wait_s(0.2) == 0.2
    assert LinkSettings(lockstep_stall_s=LOCKSTEP_STALL_S).ack_wait_s(0.2) == LOCKSTEP_STALL_S
    link = ServoLink(_SilentPort(), limits=None, settings=LinkSettings(ack_timeout_s=0.05, lockstep_stall_s=0.3))  # type: ignore[arg-type]
    t0 = time.monotonic()
    with pytest.raises(AckTimeout, match="lockstep co-simulation stalled"):
        link._transact(b"S 0\n", 0.05)
    assert 0.25 < time.monotonic() - t0 < 2.0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_lockstep_stall_limit_is_checked(bad):
    with pytest.raises(InputError, match="lockstep_stall_s"):
        LinkSettings(lockstep_stall_s=bad)
