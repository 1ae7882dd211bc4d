"""Firmware runtime: tick and transmit rates, spin-up, motors, ARK, seeds, save/restore."""

import pickle

import numpy as np
import pytest

from kilotwin.controllers.base import Firmware
from kilotwin.models.checks import ParameterError
from kilotwin.twin.channel import ChannelParams
from kilotwin.twin.firmware import FirmwareRuntime
from kilotwin.twin.module_firmware import FirmwareParams, ModuleFirmware, MotorCalibration

CAL = MotorCalibration(straight_left=80, straight_right=75, turn_left=90, turn_right=85)
T = 0.0328


class Beacon:
    """Broadcasts its uid; records what it sends and receives; wanders on its own rng."""

    def __init__(self, transmit=True, wander=False):
        self.transmit = transmit
        self.wander = wander
        self.sent = []  # (kilo_ticks, time)
        self.rx = []  # (sender uid, distance_mm, kilo_ticks, time)
        self.ark = []  # (kilo_ticks, time, message)
        self.setup_at = None

    def setup(self, fw):
        self.setup_at = (fw.kilo_ticks, fw.now_s)

    def loop(self, fw):
        if self.wander and fw.kilo_ticks % 15 == 0:
            if fw.rng.random() < 0.5:
                fw.spinup_motors()
                fw.set_motors(fw.kilo_straight_left, fw.kilo_straight_right)
            else:
                fw.set_motors(fw.kilo_turn_left, 0)
            fw.set_color((int(fw.rng.integers(0, 4)), 0, 1))

    def message_tx(self, fw):
        if not self.transmit:
            return None
        self.sent.append((fw.kilo_ticks, fw.now_s))
        return bytes([fw.uid, 0, 0, 0, 0, 0, 0, 0, 7])

    def message_rx(self, fw, data, distance_mm):
        assert len(data) == 9 and data[8] == 7
        self.rx.append((data[0], distance_mm, fw.kilo_ticks, fw.now_s))

    def ark_rx(self, fw, message):
        self.ark.append((fw.kilo_ticks, fw.now_s, dict(message)))


def _lattice(rows, cols, spacing=0.07):
    ij = np.indices((rows, cols)).reshape(2, -1).T
    return spacing * ij.astype(float)


def _runtime(rows, cols, seed=0, factory=Beacon, **kw):
    n = rows * cols
    ctrls = [factory() for _ in range(n)]
    return FirmwareRuntime(ctrls, [CAL] * n, rows=rows, cols=cols, seed=seed, **kw), ctrls


def _run(rt, t_end, pos, dt=0.005, t_start=0.0):
    steps = int(round((t_end - t_start) / dt))
    for k in range(1, steps + 1):
        rt.advance(t_start + k * dt, pos)


def test_module_firmware_is_a_firmware():
    fw = ModuleFirmware(3, 2, 2, CAL, np.random.default_rng(0))
    assert isinstance(fw, Firmware)
    assert fw.ticks_per_s == pytest.approx(30.49, abs=0.005)
    assert (fw.kilo_straight_left, fw.kilo_straight_right) == (80, 75)
    assert (fw.kilo_turn_left, fw.kilo_turn_right) == (90, 85)


def test_tick_rate_over_60_s():
    rt, _ = _runtime(2, 2)
    _run(rt, 60.0, _lattice(2, 2, 1.0))
    expected = np.floor((60.0 - rt.tick_phase_s) / T) + 1
    np.testing.assert_array_equal(rt.kilo_ticks(), expected)
    assert np.all(np.abs(rt.kilo_ticks() / 60.0 - 30.49) < 0.05)


def test_transmit_rate_isolated_modules():
    # 1 m apart: no carrier sense, every offer goes out at kilolib's 16-tick period
    rt, ctrls = _runtime(2, 2)
    _run(rt, 60.0, _lattice(2, 2, 1.0))
    for c in ctrls:
        gaps = np.diff([k for k, _ in c.sent])
        assert np.all(gaps == 16)
        assert abs(len(c.sent) / 60.0 - 1 / (16 * T)) < 1.5 / 60.0  # 1.905 Hz
    assert rt.channel.stats.sent == rt.channel.stats.offered
    phases = [c.sent[0][0] for c in ctrls]
    assert len(set(phases)) > 1  # random transmit phase


def test_transmit_rate_in_a_crowd():
    # 5 x 5 at 7 cm: carrier sense delays some messages by a back-off, ~1.9 Hz remains
    rt, ctrls = _runtime(5, 5, seed=2)
    _run(rt, 60.0, _lattice(5, 5))
    rates = np.array([len(c.sent) for c in ctrls]) / 60.0
    assert np.all((rates > 1.8) & (rates <= 1 / (16 * T) + 0.02))
    assert rt.channel.stats.backoffs > 0
    assert rt.channel.stats.collided > 0


def test_messages_arrive_with_distance_and_latency():
    rt, ctrls = _runtime(1, 2, channel_params=ChannelParams(loss_prob=0.0))
    _run(rt, 10.0, _lattice(1, 2, 0.07))
    for me, other in ((0, 1), (1, 0)):
        rx = ctrls[me].rx
        sent = ctrls[other].sent
        assert sum(t < 9.9 for _, t in sent) <= len(rx) <= len(sent)  # no loss, no collision
        assert {r[0] for r in rx} == {other + 1}
        d = np.array([r[1] for r in rx])
        bias = rt.channel.pair_bias_mm[other, me]
        assert abs(d.mean() - (70 + bias)) < 0.5 and d.std() < 1.5  # noise 1 mm, rounding
        # received at the first tick after the window in which reception ended
        sent_t = np.array([t for _, t in ctrls[other].sent[: len(rx)]])
        lag = np.array([r[3] for r in rx]) - sent_t
        dur = ChannelParams().tx_duration_s
        assert np.all(lag > dur) and np.all(lag < 2 * T + dur + 0.033)


def test_spinup_is_255_for_15_ms_then_the_set_duties():
    fw = ModuleFirmware(1, 1, 1, CAL, np.random.default_rng(0))
    fw.now_s = 1.0
    fw.set_motors(10, 20)
    fw.spinup_motors()
    fw.set_motors(80, 75)
    assert fw.duties_at(1.0) == (255, 255)
    assert fw.duties_at(1.0149) == (255, 255)
    assert fw.duties_at(1.0151) == (80, 75)


class SpinOnce(Beacon):
    def setup(self, fw):
        fw.spinup_motors()
        fw.set_motors(fw.kilo_straight_left, fw.kilo_straight_right)


def test_runtime_duties_show_the_spinup_window():
    rt, _ = _runtime(1, 3, factory=SpinOnce)
    dt = 0.0005
    hist = []
    for k in range(1, 200):
        rt.advance(k * dt, _lattice(1, 3))
        hist.append(rt.duties(k * dt))
    hist = np.array(hist)  # (steps, n, 2)
    for m in range(3):
        spinning = np.all(hist[:, m] == 255, axis=1)
        assert abs(spinning.sum() * dt - 0.015) <= dt + 1e-12
        start = np.argmax(spinning) * dt + dt
        assert abs(start - rt.tick_phase_s[m]) <= dt
        after = hist[np.flatnonzero(spinning)[-1] + 1, m]
        assert after.tolist() == [80, 75]


@pytest.mark.parametrize("left,right", [(300, 0), (-1, 0), (0, 256), (3.5, 0), (True, 0)])
def test_set_motors_rejects_bad_duties(left, right):
    fw = ModuleFirmware(1, 1, 1, CAL, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"0\.\.255"):
        fw.set_motors(left, right)


def test_bad_calibration_and_params_are_named():
    with pytest.raises(ParameterError, match="turn_right"):
        ModuleFirmware(1, 1, 1, MotorCalibration(1, 2, 3, 400), np.random.default_rng(0))
    probs = FirmwareParams(tick_period_s=0.0, tx_period_ticks=0, clock_rate_std=-1).problems()
    assert [p.split(":")[0] for p in probs] == [
        "tick_period_s",
        "clock_rate_std",
        "tx_period_ticks",
    ]


def test_set_color_is_kilolib_rgb():
    fw = ModuleFirmware(1, 1, 1, CAL, np.random.default_rng(0))
    fw.set_color((3, 0, 1))
    assert fw.color == (3, 0, 1)
    with pytest.raises(ValueError, match="0..3"):
        fw.set_color((255, 0, 0))


def test_message_tx_must_be_nine_bytes():
    class Short(Beacon):
        def message_tx(self, fw):
            return b"abc"

    rt, _ = _runtime(1, 1, factory=Short)
    with pytest.raises(ValueError, match="9 bytes"):
        rt.advance(1.0, _lattice(1, 1))


def test_silent_slot_is_polled_every_tick_until_a_message():
    class Late(Beacon):
        def message_tx(self, fw):
            if fw.kilo_ticks < 40:
                self.sent.append((fw.kilo_ticks, None))
                return None
            return super().message_tx(fw)

    rt, ctrls = _runtime(1, 1, factory=Late)
    _run(rt, 3.0, _lattice(1, 1))
    polls = [k for k, t in ctrls[0].sent if t is None]
    assert polls == list(range(polls[0], 40))  # kilolib: tx_clock stays past the period
    real = [k for k, t in ctrls[0].sent if t is not None]
    assert real[0] == 40 and real[1] == 56


def _first_tick_after(t, phase):
    return int(np.floor((t - phase) / T)) + 1


def test_ark_delivered_at_the_next_tick():
    rt, ctrls = _runtime(2, 2)
    pos = _lattice(2, 2)
    _run(rt, 1.0, pos)
    rt.send_ark(2, {"side": "left"})
    _run(rt, 1.5, pos, t_start=1.0)
    rt.broadcast_ark({"shape": "shrink"})
    _run(rt, 2.0, pos, t_start=1.5)
    for m, c in enumerate(ctrls):
        phase = rt.tick_phase_s[m]
        expect = [(_first_tick_after(1.5, phase), {"shape": "shrink"})]
        if m == 2:
            expect.insert(0, (_first_tick_after(1.0, phase), {"side": "left"}))
        assert [(k, msg) for k, _, msg in c.ark] == expect
        assert all(t > 1.0 for _, t, _ in c.ark)
    with pytest.raises(ValueError, match="module_index"):
        rt.send_ark(4, {})


def _trace(rt, ctrls, t0, t1, pos):
    out = []
    for k in range(int(round((t1 - t0) / 0.005))):
        t = t0 + (k + 1) * 0.005
        rt.advance(t, pos)
        out.append(rt.duties(t))
    rx = [list(c.rx) for c in ctrls]
    return np.array(out), rx, rt.colors(), rt.kilo_ticks(), str(rt.channel.stats)


def test_same_seed_identical_different_seed_different():
    runs = []
    for seed in (7, 7, 8):
        rt, ctrls = _runtime(3, 3, seed=seed, factory=lambda: Beacon(wander=True))
        duties, rx, colors, *_ = _trace(rt, ctrls, 0.0, 4.0, _lattice(3, 3))
        runs.append((duties, rx, colors))
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]
    assert not np.array_equal(runs[0][0], runs[2][0])
    assert runs[0][1] != runs[2][1]


def test_module_streams_are_independent():
    rt, _ = _runtime(2, 2)
    draws = [rt.firmware(m).rng.random() for m in range(4)]
    assert len(set(draws)) == 4
    assert [rt.firmware(m).uid for m in range(4)] == [1, 2, 3, 4]


def test_save_restore_replays_bit_identically():
    rt, ctrls = _runtime(3, 3, seed=11, factory=lambda: Beacon(wander=True))
    pos = _lattice(3, 3)
    _run(rt, 2.0, pos)
    rt.send_ark(0, {"side": "right"})
    rt.advance(2.0001, pos)  # a partial slot, ARK queued
    rt.send_ark(4, {"go": 1})
    state = rt.get_state()
    pickle.loads(pickle.dumps(state))  # picklable
    first = _trace(rt, [rt.controller(m) for m in range(9)], 2.0001, 5.0001, pos)
    for _ in range(2):  # the state stays reusable
        rt.set_state(state)
        again = _trace(rt, [rt.controller(m) for m in range(9)], 2.0001, 5.0001, pos)
        assert np.array_equal(first[0], again[0])
        assert first[1] == again[1]
        assert np.array_equal(first[2], again[2]) and np.array_equal(first[3], again[3])
        assert first[4] == again[4]
    assert any(c.ark for c in (rt.controller(0), rt.controller(4)))
    assert sum(len(r) for r in first[1]) > 300


def test_unequal_clocks_tick_at_their_own_rate():
    params = FirmwareParams(clock_rate_std=0.01)
    rt, _ = _runtime(2, 3, seed=3, params=params)
    _run(rt, 30.0, _lattice(2, 3))
    expected = np.floor((30.0 - rt.tick_phase_s) / rt.tick_period_s) + 1
    np.testing.assert_array_equal(rt.kilo_ticks(), expected)
    assert np.ptp(rt.tick_period_s) > 0


def test_equal_clock_fast_path_matches_general_path():
    # the per-slot schedule of equal clocks equals the general (drifting-clock) one at zero drift
    a, ca = _runtime(3, 3, seed=5, factory=lambda: Beacon(wander=True))
    b, cb = _runtime(3, 3, seed=5, factory=lambda: Beacon(wander=True))
    b._order = None  # force the general schedule
    pos = _lattice(3, 3)
    ta, tb = _trace(a, ca, 0.0, 3.0, pos), _trace(b, cb, 0.0, 3.0, pos)
    assert np.array_equal(ta[0], tb[0]) and ta[1] == tb[1] and ta[4] == tb[4]


def test_runtime_rejects_mismatched_inputs():
    with pytest.raises(ValueError, match="4 controllers"):
        FirmwareRuntime([Beacon()], [CAL], rows=2, cols=2, seed=0)
    c = Beacon()
    with pytest.raises(ValueError, match="own controller"):
        FirmwareRuntime([c, c], [CAL, CAL], rows=1, cols=2, seed=0)


class SleepyBeacon(Beacon):
    """A Beacon that acts every 7th tick only and says so (next_wake_tick)."""

    def __init__(self):
        super().__init__(transmit=True, wander=False)
        self.loops = []  # (kilo_ticks, time)
        self._wake = 0

    def loop(self, fw):
        k = fw.kilo_ticks
        if k < self._wake:
            return
        self.loops.append((k, fw.now_s))
        fw.set_motors(fw.kilo_straight_left if k % 2 else 0, 0)
        fw.set_color((k % 4, 0, 0))
        self._wake = k + 7

    def next_wake_tick(self, fw):
        return self._wake


def test_skipping_idle_ticks_sees_the_same_ticks_messages_and_motors():
    pos = _lattice(3, 3)
    runs = []
    for skip in (True, False):
        rt, ctrls = _runtime(3, 3, seed=5, factory=SleepyBeacon, skip_idle_ticks=skip)
        duties = []
        for k in range(1, 601):  # 3 s in 5 ms steps
            rt.advance(k * 0.005, pos)
            duties.append(rt.duties(k * 0.005))
        rt.send_ark(4, {"go": 1})
        _run(rt, 3.5, pos, t_start=3.0)
        runs.append((ctrls, np.array(duties), rt.kilo_ticks(), rt.colors()))
    (fast, d_fast, k_fast, c_fast), (ref, d_ref, k_ref, c_ref) = runs
    for a, b in zip(fast, ref, strict=True):
        assert a.rx == b.rx and a.sent == b.sent and a.loops == b.loops and a.ark == b.ark
    assert sum(len(c.rx) for c in ref) > 300
    np.testing.assert_array_equal(d_fast, d_ref)
    np.testing.assert_array_equal(k_fast, k_ref)
    np.testing.assert_array_equal(c_fast, c_ref)


def test_ark_queued_mid_window_reaches_a_sleeping_module_at_its_next_tick():
    # equal clocks, idle ticks skipped: the window's list of ticks that run is made at its
    # first tick; an ARK message queued after that must still wake its module this window
    pos = _lattice(3, 3)
    arks = []
    for skip in (True, False):
        rt, ctrls = _runtime(3, 3, seed=2, factory=SleepyBeacon, skip_idle_ticks=skip)
        for k in range(1, 801):  # 4 s in 5 ms steps, an ARK message every 50 ms
            if k % 10 == 0 and k < 800:
                rt.send_ark(k // 10 % 9, {"n": k})
            if k % 170 == 0:
                rt.broadcast_ark({"all": k})
            rt.advance(k * 0.005, pos)
        arks.append([c.ark for c in ctrls])
    fast, reference = arks
    assert fast == reference
    assert sum(len(a) for a in reference) == 79 + 4 * 9
    late = [  # delivered at a tick after the first tick of the window the message came in
        (k, t) for a in reference for k, t, msg in a if "n" in msg and t - msg["n"] * 0.005 > T
    ]
    assert not late


class RudeBeacon(SleepyBeacon):
    """Declares next_wake_tick but drives its motors from message_rx: a broken promise."""

    def message_rx(self, fw, data, distance_mm):
        fw.set_motors(1, 1)


def test_message_rx_that_sets_motors_breaks_the_wake_contract_loudly():
    rt, _ = _runtime(2, 2, seed=1, factory=RudeBeacon)
    with pytest.raises(RuntimeError, match="message_rx set the motors or LED"):
        _run(rt, 2.0, _lattice(2, 2))


def test_duty_updates_report_exactly_the_changes_of_duties():
    """Applying duty_updates() to a copy keeps it equal to duties(t), spin-ups included."""
    rt, _ = _runtime(3, 3, seed=2, factory=lambda: Beacon(wander=True))
    pos = _lattice(3, 3)
    mirror = np.full((9, 2), -1)
    n_updates = 0
    for k in range(1, 801):  # 4 s in 5 ms steps
        t = k * 0.005
        rt.advance(t, pos)
        for m, left, right in rt.duty_updates(t):
            mirror[m] = (left, right)
            n_updates += 1
        np.testing.assert_array_equal(mirror, rt.duties(t))
        if k == 400:
            rt.reset_duty_updates()  # e.g. after duties were set elsewhere: all again
            assert len(rt.duty_updates(t)) == 9
    assert n_updates > 50  # spin-ups and turns happened
