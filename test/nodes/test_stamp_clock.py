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


class _Logger:
    def __init__(self):
        self.lines = []

    def info(self, text, **_kw):
        self.lines.append(('info', text))

    def warning(self, text, **_kw):
        self.lines.append(('warning', text))


class _Node:
    def __init__(self):
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


def test_no_input_yet_is_information_at_start_then_a_warning(monkeypatch):
    """Every start holds until the first odometry: within STARTUP_GRACE_S that is logged as
    information ('no odometry yet'), past it (a wrong topic) as a warning; a lost input is a
    warning at once."""
    wall = [100.0]
    monkeypatch.setattr(failsafe.time, 'monotonic', lambda: wall[0])
    node = _Node()
    log = failsafe.ModeLog(node, failsafe.PositionMode.NOMINAL)
    wd = Watchdog(0.5)
    assert wd.stale_reason(0.0, 'odometry') == 'no odometry yet'
    assert log.set(failsafe.PositionMode.BLIND_HOLD, 0.0, wd.stale_reason(0.0, 'odometry'),
                   wd.last is None)
    assert node.logger.lines == [('info', 'failsafe NOMINAL -> BLIND_HOLD: no odometry yet')]
    wall[0] += failsafe.STARTUP_GRACE_S + 0.1     # still nothing: now it is a fault
    log.set(failsafe.PositionMode.BLIND_HOLD, 5.1, 'no odometry yet', True)
    assert node.logger.lines[-1] == ('warning', 'failsafe BLIND_HOLD active: no odometry yet')
    wd.feed(6.0)
    assert log.set(failsafe.PositionMode.NOMINAL, 6.0)
    assert wd.stale_reason(7.0, 'odometry') == 'odometry age 1.00 s'
    log.set(failsafe.PositionMode.BLIND_HOLD, 7.0, wd.stale_reason(7.0, 'odometry'), False)
    assert node.logger.lines[-2:] == [
        ('info', 'failsafe BLIND_HOLD -> NOMINAL'),
        ('warning', 'failsafe NOMINAL -> BLIND_HOLD: odometry age 1.00 s')]
