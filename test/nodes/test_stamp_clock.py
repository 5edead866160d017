"""StampClock (lockstep node time from input stamps): it continues on the wall clock only while
no input arrives (a dead plant), and any input, even a re-sent step, makes it current again."""

from quad_fntsmc.nodes import failsafe
from quad_fntsmc.nodes.failsafe import StampClock, Watchdog


def test_stall_then_resent_step_is_fresh(monkeypatch):
    wall = [100.0]
    monkeypatch.setattr(failsafe.time, 'monotonic', lambda: wall[0])
    clock = StampClock(stall_s=1.0)
    ref_wd, odom_wd = Watchdog(0.5), Watchdog(0.5)
    clock.observe(0)
    ref_wd.feed(clock.now())                 # the reference of step 0 arrives
    assert clock.now() == 0.0
    wall[0] = 101.6                          # 1.6 s of wall time without any input
    assert clock.stalled and abs(clock.now() - 1.6) < 1e-9   # a dead plant ages every input
    assert not ref_wd.fresh(clock.now())
    clock.observe(0)                         # the plant re-sends step 0: it is alive
    odom_wd.feed(clock.now())
    assert not clock.stalled and clock.now() == 0.0
    assert ref_wd.fresh(clock.now()) and odom_wd.fresh(clock.now())   # step 0 runs NOMINAL
    wall[0] = 101.7
    clock.observe(2_000_000)
    assert clock.now() == 0.002
