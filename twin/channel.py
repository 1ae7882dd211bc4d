"""IR broadcast channel: range, carrier sense with back-off, collisions, loss, distance noise.

Every module broadcasts to whoever its IR signal reaches. The runtime calls
:meth:`IRChannel.step_lists` (Python lists, its hot path; :meth:`IRChannel.step` is
the same as arrays) once per firmware tick window with the transmissions offered in
it; a sender that senses another in-range transmitter backs off a random delay and
retries (kilolib), possibly in a later window. Two transmissions that overlap in
time at a receiver reached by both are both lost there. Survivors are dropped
independently with ``loss_prob`` and delivered with kilolib-like distance estimates
in integer millimetres. Sources: docs/twin.md.

Where a C compiler is found the window is resolved by compiled code (twin/c/channel.c)
that draws the same numbers from the same generator in the same order and so gives the
same results to the bit; without one, or with ``compiled=False``, by the Python below
(the reference).
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from kilotwin.controllers.c_build import BASE_FLAGS, build_shared
from kilotwin.models import checks

# kilolib message_send.S: 3 leading bit slots + 12 bytes x 10 bits, 256 cycles per bit at 8 MHz.
_KILOLIB_MESSAGE_S = (3 + 12 * 10) * 256 / 8e6

# (sender, receiver, distance_mm, time_s) of a window's deliveries, as parallel lists
_Deliveries = tuple[list[int], list[int], list[int], list[float]]


@dataclass(frozen=True)
class ChannelParams:
    """Parameters of the IR channel (SI units unless the name says mm)."""

    range_mean_m: float = 0.15  # spec 1.1: "about 15 cm on average"
    range_std_frac: float = 0.10  # per-module spread, assumption (battery/surface dependent)
    range_clip_frac: float = 0.5  # drawn ranges clipped to mean * (1 +- this), assumption
    loss_prob: float = 0.05  # independent drop per (message, receiver): assumption (Kilombo, ARGoS)
    tx_duration_s: float = _KILOLIB_MESSAGE_S  # 3.94 ms on air (kilolib message_send.S)
    sense_blind_s: float = 64e-6  # kilolib listens 2 bit times after its first pulse
    backoff_max_s: float = 0.0328  # kilolib rand()&0xFF timer-0 counts of 128 us
    touch_distance_mm: float = 33.0  # kilolib estimate_distance(): touching robots read 33 mm
    max_distance_mm: int = 255  # estimate_distance() returns uint8_t: at most 255
    pair_bias_std_mm: float = 2.0  # per ordered pair; Rubenstein 2012: accuracy about +-2 mm
    noise_std_mm: float = 1.0  # per message; Rubenstein 2012: precision under 1 mm
    gain_std: float = 0.0  # per receiver, Kilombo a(d - 2r) + 2r; no figure given: off

    def problems(self) -> list[str]:
        """Every invalid field, named (empty when the set is valid)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        positive = ("range_mean_m", "tx_duration_s", "backoff_max_s", "touch_distance_mm")
        probs = checks.positive({k: fields[k] for k in positive})
        non_neg = (
            "range_std_frac",
            "range_clip_frac",
            "sense_blind_s",
            "pair_bias_std_mm",
            "noise_std_mm",
            "gain_std",
        )
        probs += checks.non_negative({k: fields[k] for k in non_neg})
        probs += checks.finite({"loss_prob": self.loss_prob})
        if not any(p.startswith("loss_prob") for p in probs) and not 0.0 <= self.loss_prob <= 1.0:
            probs.append(f"loss_prob: must be in [0, 1], got {self.loss_prob!r}")
        if not any(p.startswith("range_clip_frac") for p in probs) and self.range_clip_frac >= 1.0:
            probs.append(f"range_clip_frac: must be < 1, got {self.range_clip_frac!r}")
        if not any(p.startswith("sense_blind_s") for p in probs) and not any(
            p.startswith("tx_duration_s") for p in probs
        ):
            if self.sense_blind_s >= self.tx_duration_s:
                probs.append("sense_blind_s: must be shorter than tx_duration_s")
        if not isinstance(self.max_distance_mm, int) or isinstance(self.max_distance_mm, bool):
            probs.append(f"max_distance_mm: expected an int, got {self.max_distance_mm!r}")
        elif self.max_distance_mm < self.touch_distance_mm:
            probs.append("max_distance_mm: must be >= touch_distance_mm")
        elif self.max_distance_mm > 255:
            probs.append(
                "max_distance_mm: must be <= 255 (estimate_distance() returns a uint8_t), "
                f"got {self.max_distance_mm}"
            )
        return probs

    def validate(self) -> ChannelParams:
        """Self, or one ParameterError naming every bad field."""
        checks.raise_if(self.problems(), "ChannelParams")
        return self


@dataclass
class ChannelStats:
    """Cumulative counters: messages (offered, sent) and receptions (the rest)."""

    offered: int = 0  # transmissions handed to the channel by the firmware
    backoffs: int = 0  # failed carrier senses (each one a random back-off and retry)
    sent: int = 0  # transmissions that went on air
    reached: int = 0  # (message, receiver) pairs within the sender's range
    collided: int = 0  # of those, lost to an overlapping transmission (or own transmission)
    lost: int = 0  # of the rest, dropped with loss_prob
    delivered: int = 0  # delivered with a distance estimate


@dataclass(frozen=True)
class StepResult:
    """What one :meth:`IRChannel.step` produced; parallel int/float arrays.

    Deliveries are in reception-time order (ties: by sender's start, then receiver).
    """

    sender: np.ndarray  # (k,) module index of each delivery
    receiver: np.ndarray  # (k,) module index
    distance_mm: np.ndarray  # (k,) int, estimate_distance() at the receiver
    time_s: np.ndarray  # (k,) end of reception
    sent_sender: np.ndarray  # (m,) transmissions that went on air in this window
    sent_time_s: np.ndarray  # (m,) their start times


class WindowLists(NamedTuple):
    """:class:`StepResult` as Python sequences, from :meth:`IRChannel.step_lists`."""

    sent_sender: Sequence[int]
    sent_time_s: Sequence[float]
    sender: Sequence[int]
    receiver: Sequence[int]
    distance_mm: Sequence[int]
    time_s: Sequence[float]


_NOTHING = WindowLists((), (), (), (), (), ())


class IRChannel:
    """The shared IR medium of ``n_modules`` modules; per-module and per-pair noise drawn once.

    ``compiled``: None (default) resolves windows with the compiled kernel where a C
    compiler is found, else in Python; False always in Python (the reference); True
    requires the kernel. Both give the same results to the bit.
    """

    def __init__(
        self,
        n_modules: int,
        params: ChannelParams,
        rng: np.random.Generator,
        *,
        compiled: bool | None = None,
    ):
        params.validate()
        if n_modules < 1:
            raise ValueError(f"n_modules: must be >= 1, got {n_modules}")
        self.n = n_modules
        self.params = params
        self.rng = rng
        p = params
        lo, hi = 1.0 - p.range_clip_frac, 1.0 + p.range_clip_frac
        frac = np.clip(1.0 + p.range_std_frac * rng.standard_normal(n_modules), lo, hi)
        self.range_m = p.range_mean_m * frac  # (n,) how far each module's emitter reaches
        bias = p.pair_bias_std_mm * rng.standard_normal((n_modules, n_modules))
        np.fill_diagonal(bias, 0.0)
        self.pair_bias_mm = bias  # [sender, receiver]; i->j and j->i drawn independently
        self.gain = 1.0 + p.gain_std * rng.standard_normal(n_modules)  # per receiver
        self._unit_gain = bool(np.all(self.gain == 1.0))
        # list forms for the per-window work (drawn once, never changed)
        self._range_list = self.range_m.tolist()
        self._bias_rows = self.pair_bias_mm.tolist()
        self._gain_list = self.gain.tolist()
        self.time_s = 0.0  # start of the next window
        self.stats = ChannelStats()
        self._retries: list[tuple[float, int, int]] = []  # (time, seq, sender) beyond the window
        self._seq = 0
        self._pending = [False] * n_modules  # has a backed-off message waiting
        # transmissions still on air or not yet resolved: (start_s, sender)
        self._air_start: list[float] = []
        self._air_sender: list[int] = []
        self._air_done: list[bool] = []
        # the compiled kernel's state (twin/c/channel.c) replaces the four fields above
        lib = _kernel() if compiled is not False else None
        if compiled and lib is None:
            raise RuntimeError("IRChannel(compiled=True): no C compiler to build twin/c/channel.c")
        self.compiled = lib is not None
        self._cstate: np.ndarray | None = None
        self._cbusy = False  # transmissions on air or backed off in the kernel's state
        self._scratch: _Scratch | None = None  # buffers of the kernel; not part of the state
        if self.compiled:
            self._cstate = _new_state(lib, n_modules, 2 * n_modules + 8)

    def __getstate__(self) -> dict:
        """Everything but the kernel's scratch buffers (rebuilt at the next window)."""
        return {**self.__dict__, "_scratch": None}

    def __setstate__(self, state: dict) -> None:
        """A kernel's state unpickled where no kernel can be built goes on in Python."""
        self.__dict__.update(state)
        if self.compiled and _kernel() is None:
            self._take_kernel_state()

    def _take_kernel_state(self) -> None:
        """The Python reference's fields from the kernel's state buffer (ch_head_t, arrays)."""
        n, cap, seq, n_air, n_retry = self._cstate[:40].view(np.int64).tolist()
        floats = self._cstate[40 : 40 + 8 * (cap + n)].view(float)
        ints = self._cstate[40 + 8 * (cap + n) :].view(np.int64)
        retry_t = floats[cap : cap + n_retry].tolist()
        retry_seq = ints[2 * cap : 2 * cap + n_retry].tolist()
        retry_s = ints[2 * cap + n : 2 * cap + n + n_retry].tolist()
        self._air_start = floats[:n_air].tolist()
        self._air_sender = ints[:n_air].tolist()
        self._air_done = [bool(x) for x in ints[cap : cap + n_air].tolist()]
        self._retries = list(zip(retry_t, retry_seq, retry_s, strict=True))
        heapq.heapify(self._retries)
        self._seq = seq
        self._pending = [bool(x) for x in ints[2 * cap + 2 * n : 2 * cap + 3 * n].tolist()]
        self.compiled, self._cstate, self._cbusy, self._scratch = False, None, False, None

    def pending_senders(self) -> np.ndarray:
        """Indices of modules whose message is backed off and waits for a retry."""
        if self.compiled:
            flags = np.zeros(self.n, dtype=np.uint8)
            _kernel().ch_pending(self._cstate.ctypes.data, flags.ctypes.data)
            return np.flatnonzero(flags)
        return np.flatnonzero(np.asarray(self._pending, dtype=bool))

    def reach(self, positions_xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance_m (n, n), reach (n, n) bool: sender row reaches receiver column)."""
        pos = np.asarray(positions_xy_m, dtype=float)
        if pos.shape != (self.n, 2):
            raise ValueError(f"positions_xy_m: expected shape ({self.n}, 2), got {pos.shape}")
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.sqrt(diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1])
        reach = dist <= self.range_m[:, None]
        np.fill_diagonal(reach, False)
        return dist, reach

    def distance_estimate_mm(
        self, sender: np.ndarray, receiver: np.ndarray, distance_m: np.ndarray
    ) -> np.ndarray:
        """kilolib-like estimate (int mm) of true centre distances, with bias, gain and noise."""
        sender = np.asarray(sender, dtype=np.int64)
        receiver = np.asarray(receiver, dtype=np.int64)
        d_mm = 1000.0 * np.asarray(distance_m, dtype=float)
        shape = np.broadcast_shapes(sender.shape, receiver.shape, d_mm.shape)
        flat = [np.broadcast_to(x, shape).reshape(-1).tolist() for x in (sender, receiver, d_mm)]
        noise = self.rng.standard_normal(len(flat[0])).tolist()
        return np.array(self._estimates_mm(*flat, noise), dtype=np.int64).reshape(shape)

    def _estimates_mm(
        self, senders: list[int], receivers: list[int], d_mm: list[float], noise: list[float]
    ) -> list[int]:
        """The estimates of true distances ``d_mm`` given standard-normal draws ``noise``.

        touch + gain * (d - touch) + pair bias + noise, rounded half to even and
        saturated to [touch, max] (Kilombo's gain form; docs/twin.md).
        """
        p = self.params
        std, touch, top = p.noise_std_mm, p.touch_distance_mm, p.max_distance_mm
        bias, gain, unit = self._bias_rows, self._gain_list, self._unit_gain
        floor_mm = int(touch)  # a saturated estimate, in whole mm as kilolib's uint8
        out = []
        for s, r, d, z in zip(senders, receivers, d_mm, noise, strict=True):
            excess = d - touch
            est = round(
                (touch + excess if unit else touch + gain[r] * excess) + bias[s][r] + std * z
            )
            out.append(floor_mm if est < touch else top if est > top else est)
        return out

    def step(
        self,
        t_end_s: float,
        senders: np.ndarray | list[int],
        start_times_s: np.ndarray | list[float],
        positions_xy_m: np.ndarray,
    ) -> StepResult:
        """Resolve the window [time_s, t_end_s): offers plus carried-over retries.

        A sender may have one message in the channel at a time (offered, or backed
        off and waiting). Messages whose reception ends by ``t_end_s`` are delivered
        now; later ones, and retries after ``t_end_s``, carry over to the next call.
        """
        w = self.step_lists(t_end_s, senders, start_times_s, positions_xy_m)
        ints = [np.array(x, dtype=np.int64) for x in (w.sender, w.receiver, w.distance_mm)]
        sent = np.array(w.sent_sender, dtype=np.int64)
        return StepResult(*ints, np.array(w.time_s, dtype=float), sent, np.array(w.sent_time_s))

    def step_lists(
        self,
        t_end_s: float,
        senders: np.ndarray | list[int],
        start_times_s: np.ndarray | list[float],
        positions_xy_m: np.ndarray,
    ) -> WindowLists:
        """:meth:`step` as Python lists (the runtime's hot path), fields as in StepResult."""
        t0 = self.time_s
        s_list = _as_list(senders, np.int64)
        t_list = _as_list(start_times_s, float)
        if len(s_list) != len(t_list):
            raise ValueError("senders and start_times_s must have the same length")
        if t_end_s < t0:
            raise ValueError(f"t_end_s: {t_end_s} is before the channel time {t0}")
        if self.compiled:
            return self._step_compiled(t0, t_end_s, s_list, t_list, positions_xy_m)
        if s_list:
            if min(s_list) < 0 or max(s_list) >= self.n:
                raise ValueError(f"senders: indices must be in 0..{self.n - 1}")
            if min(t_list) < t0 or max(t_list) >= t_end_s:
                raise ValueError(f"start_times_s: must lie in the window [{t0}, {t_end_s})")
            if len(set(s_list)) != len(s_list) or any(self._pending[s] for s in s_list):
                raise ValueError("senders: a module may have only one message in the channel")
        self.time_s = t_end_s
        self.stats.offered += len(s_list)
        if not s_list and not self._retries and not self._air_start:
            return _NOTHING

        pos = np.asarray(positions_xy_m, dtype=float)
        if pos.shape != (self.n, 2):
            raise ValueError(f"positions_xy_m: expected shape ({self.n}, 2), got {pos.shape}")
        seq0 = self._seq
        events = [(t, seq0 + i, s) for i, (t, s) in enumerate(zip(t_list, s_list, strict=True))]
        self._seq += len(events)
        while self._retries and self._retries[0][0] < t_end_s:
            t, seq, s = heapq.heappop(self._retries)
            self._pending[s] = False
            events.append((t, seq, s))
        heapq.heapify(events)
        sent_s, sent_t = self._transmit(events, pos, t_end_s)
        return WindowLists(sent_s, sent_t, *self._resolve(pos, t_end_s))

    def _transmit(
        self, events: list[tuple[float, int, int]], pos: np.ndarray, t_end_s: float
    ) -> tuple[list[int], list[float]]:
        """Carrier sense each attempt in time order: go on air, or back off and retry."""
        p = self.params
        reach_m = self._range_list
        xy: list[complex] | None = None  # positions as Python complex, made when first needed
        dur, blind, backoff = p.tx_duration_s, p.sense_blind_s, p.backoff_max_s
        air_start, air_sender, air_done = self._air_start, self._air_sender, self._air_done
        sent_s: list[int] = []
        sent_t: list[float] = []
        while events:
            t, seq, s = heapq.heappop(events)
            busy = False
            for a_t, a_s in zip(air_start, air_sender, strict=True):
                if a_t <= t - blind and a_t + dur > t:
                    if xy is None:
                        xy = _complex_xy(pos).tolist()
                    if point_distance(xy[a_s], xy[s]) <= reach_m[a_s]:
                        busy = True
                        break
            if busy:
                self.stats.backoffs += 1
                t_retry = t + backoff * (1.0 - self.rng.random())  # in (0, backoff_max_s]
                if t_retry < t_end_s:
                    heapq.heappush(events, (t_retry, seq, s))
                else:
                    heapq.heappush(self._retries, (t_retry, seq, s))
                    self._pending[s] = True
            else:
                air_start.append(t)
                air_sender.append(s)
                air_done.append(False)
                sent_s.append(s)
                sent_t.append(t)
        self.stats.sent += len(sent_s)
        return sent_s, sent_t

    def _resolve(self, pos: np.ndarray, t_end_s: float) -> _Deliveries:
        """Deliver every transmission whose reception ends by ``t_end_s``, in start-time order.

        A receiver in range of an overlapping transmission (or sending one) is jammed.
        Written for few transmissions on air (a handful per window) and a few dozen
        deliveries: one numpy call for the distances, the rest on Python lists.
        """
        p = self.params
        dur = p.tx_duration_s
        a_start, a_sender, a_done = self._air_start, self._air_sender, self._air_done
        ready = [j for j, t in enumerate(a_start) if not a_done[j] and t + dur <= t_end_s]
        out: _Deliveries = ([], [], [], [])
        if ready:
            ready.sort(key=a_start.__getitem__)  # stable: equal starts keep their order
            z = _complex_xy(pos)
            dist = distances_into(z[a_sender][:, None] - z).tolist()  # (M, n): sender to module
            reach_m = self._range_list
            heard_k: list[int] = []  # (transmission, receiver) that no overlap jams, in order
            heard_r: list[int] = []
            n_reached = 0
            for k in ready:
                s, t_k, rs = a_sender[k], a_start[k], reach_m[a_sender[k]]
                reached = [r for r, d in enumerate(dist[k]) if d <= rs and r != s]
                n_reached += len(reached)
                for j, t in enumerate(a_start):
                    if j != k and abs(t_k - t) < dur:  # overlapping transmission j jams ...
                        sj, row_j, rj = a_sender[j], dist[j], reach_m[a_sender[j]]
                        # ... whoever it reaches, and its sender, busy sending
                        reached = [r for r in reached if r != sj and not row_j[r] <= rj]
                a_done[k] = True
                heard_k += [k] * len(reached)
                heard_r += reached
            n_heard = len(heard_r)
            loss = p.loss_prob
            kept = [i for i, u in enumerate(self.rng.random(n_heard).tolist()) if u >= loss]
            self.stats.reached += n_reached
            self.stats.collided += n_reached - n_heard
            self.stats.lost += n_heard - len(kept)
            self.stats.delivered += len(kept)
            senders = [a_sender[heard_k[i]] for i in kept]
            receivers = [heard_r[i] for i in kept]
            d_mm = [1000.0 * dist[heard_k[i]][heard_r[i]] for i in kept]
            noise = self.rng.standard_normal(len(kept)).tolist()
            estimates = self._estimates_mm(senders, receivers, d_mm, noise)
            out = (senders, receivers, estimates, [a_start[heard_k[i]] + dur for i in kept])
        # keep what may still block carrier sense or overlap a transmission not yet resolved
        keep = [j for j, t in enumerate(a_start) if t + 2.0 * dur > t_end_s]
        if len(keep) < len(a_start):
            self._air_start = [a_start[j] for j in keep]
            self._air_sender = [a_sender[j] for j in keep]
            self._air_done = [a_done[j] for j in keep]
        return out

    def _step_compiled(
        self,
        t0: float,
        t_end_s: float,
        s_list: list[int],
        t_list: list[float],
        positions_xy_m: np.ndarray,
    ) -> WindowLists:
        """``step_lists`` by the kernel: carrier sense, receptions, estimates (three calls)."""
        k = len(s_list)
        if not s_list and not self._cbusy:
            self.time_s = t_end_s
            return _NOTHING
        sc = self._ready_scratch(positions_xy_m)
        if k <= self.n:
            sc.in_s[:k] = s_list
            sc.in_t[:k] = t_list
            in_s, in_t = sc.in_s_at, sc.in_t_at
        else:  # more offers than modules: the kernel refuses them (a sender twice)
            arr_s, arr_t = np.array(s_list, dtype=np.int64), np.array(t_list, dtype=float)
            in_s, in_t = arr_s.ctypes.data, arr_t.ctypes.data
        n_sent, n_kept = self._window(t0, t_end_s, in_s, in_t, k, positions_xy_m)
        sc = self._scratch
        sent_s, sent_t = sc.sent_s[:n_sent].tolist(), sc.sent_t[:n_sent].tolist()
        if not n_kept:
            return WindowLists(sent_s, sent_t, [], [], [], [])
        return WindowLists(
            sent_s,
            sent_t,
            sc.kept_s[:n_kept].tolist(),
            sc.kept_r[:n_kept].tolist(),
            sc.est[:n_kept].tolist(),
            sc.kept_t[:n_kept].tolist(),
        )

    def window_buffers(self, positions_xy_m: np.ndarray) -> _Scratch:
        """The kernel's buffers holding these positions, for the compiled runtime
        (twin/c/runtime.c), which resolves the window in them; then :meth:`account`."""
        if not self.compiled:
            raise RuntimeError("window_buffers: this channel runs in Python")
        return self._ready_scratch(positions_xy_m)

    def kernel_buffers(self) -> _Scratch:
        """The kernel's buffers for this state and generator, positions as they are (the
        whole step in C, twin/c/window.c, writes them at each window's end)."""
        if not self.compiled:
            raise RuntimeError("kernel_buffers: this channel runs in Python")
        sc = self._scratch
        if sc is None or sc.state is not self._cstate or sc.rng is not self.rng:
            sc = self._scratch = _Scratch(self)
        return sc

    def grow(self, positions_xy_m: np.ndarray) -> _Scratch:
        """Twice the room on air (the kernel asked for it; nothing changed); new buffers."""
        self._cstate = _grown_state(_kernel(), self._cstate, self.n)
        sc = self._scratch = _Scratch(self)
        sc.pos[...] = positions_xy_m
        return sc

    def account(self, offered: int, t_end_s: float) -> None:
        """A window resolved in the buffers, to ``t_end_s``: its counters into ``stats``."""
        backoffs, sent, reached, collided, lost, delivered, _, _, _, busy = (
            self._scratch.out.tolist()
        )
        st = self.stats
        st.offered += offered
        st.backoffs += backoffs
        st.sent += sent
        st.reached += reached
        st.collided += collided
        st.lost += lost
        st.delivered += delivered
        self._cbusy = bool(busy)
        self.time_s = t_end_s

    def _ready_scratch(self, positions_xy_m: np.ndarray) -> _Scratch:
        """The kernel's buffers for this state and generator, holding these positions."""
        sc = self.kernel_buffers()
        if np.shape(positions_xy_m) != (self.n, 2):
            shape = np.shape(positions_xy_m)
            raise ValueError(f"positions_xy_m: expected shape ({self.n}, 2), got {shape}")
        sc.pos[...] = positions_xy_m
        return sc

    def _window(
        self, t0: float, t_end_s: float, in_s: int, in_t: int, k: int, positions_xy_m
    ) -> tuple[int, int]:
        """The kernel's window on offers at addresses in_s, in_t: (sent, kept) in the buffers."""
        sc = self._scratch
        lib = sc.lib
        while True:
            n_sent = lib.ch_transmit(sc.state_at, t0, t_end_s, sc.par_at, in_s, in_t, k, *sc.tx_at)
            if n_sent != _E_ROOM:
                break
            sc = self.grow(positions_xy_m)  # more room on air
        if n_sent < 0:
            raise kernel_error(n_sent, self.n, t0, t_end_s)
        out = sc.out
        n_air, n_ready = int(out[_O_N_AIR]), int(out[_O_N_READY])
        dist_at = 0
        if n_ready:  # numpy's distances from each transmission on air, as the reference's
            rows = sc.z[sc.air_s[:n_air]]
            diff = np.subtract(
                rows[:, None], sc.z, out=sc.diff[: n_air * self.n].reshape(n_air, -1)
            )
            distances_into(diff, sc.dist[: n_air * self.n].reshape(n_air, -1))
            dist_at = sc.dist_at
        if n_air:
            lib.ch_resolve(sc.state_at, t_end_s, sc.par_at, dist_at, *sc.resolve_at)
        self.account(k, t_end_s)
        n_kept = int(out[_O_N_KEPT])
        if n_kept:
            self.rng.standard_normal(out=sc.noise[:n_kept])
            lib.ch_estimates(self.n, n_kept, *sc.estimates_at)
        return n_sent, n_kept


# --- the compiled kernel (twin/c/channel.c) ----------------------------------------------
_E_ROOM = -4  # ch_transmit: the on-air list needs more room (nothing changed)
_KERNEL_ERRORS = {
    -1: "senders: indices must be in 0..{n1}",
    -2: "start_times_s: must lie in the window [{t0}, {t1})",
    -3: "senders: a module may have only one message in the channel",
}
_O_N_AIR, _O_N_READY, _O_N_KEPT, _N_OUT = 6, 7, 8, 10  # channel.h's O_* enum: counters, sizes


def kernel_error(code: int, n: int, t0: float, t1: float) -> ValueError:
    """The error of ch_transmit's (negative) code, in words."""
    return ValueError(_KERNEL_ERRORS[code].format(n1=n - 1, t0=t0, t1=t1))


@functools.cache
def _kernel() -> ctypes.CDLL | None:
    """twin/c/channel.c compiled (cached by content) and loaded; None without a compiler."""
    src = Path(str(resources.files("kilotwin.twin") / "c" / "channel.c"))
    try:
        path = build_shared(
            "channel", [src], [src.parent], [src.with_suffix(".h")], [*BASE_FLAGS], label=src
        )
        lib = ctypes.CDLL(str(path))
    except (checks.ParameterError, OSError):  # no compiler, no cache folder: Python runs
        return None
    ptr, i64, f64 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    lib.ch_state_bytes.argtypes = [i64, i64]
    lib.ch_state_bytes.restype = ctypes.c_size_t
    lib.ch_init.argtypes = [ptr, i64, i64]
    lib.ch_init.restype = None
    lib.ch_grow.argtypes = [ptr, ptr, i64]
    lib.ch_grow.restype = None
    lib.ch_pending.argtypes = [ptr, ptr]
    lib.ch_pending.restype = None
    lib.ch_transmit.argtypes = [ptr, f64, f64, ptr, ptr, ptr, i64] + [ptr] * 8
    lib.ch_transmit.restype = i64
    lib.ch_resolve.argtypes = [ptr, f64] + [ptr] * 11
    lib.ch_resolve.restype = None
    lib.ch_estimates.argtypes = [i64, i64] + [ptr] * 8
    lib.ch_estimates.restype = None
    return lib


def _state_cap(state: np.ndarray) -> int:
    """Room on air of a kernel state (ch_head_t: n, cap, ...)."""
    return int(state[8:16].view(np.int64)[0])


def _new_state(lib: ctypes.CDLL, n: int, cap: int) -> np.ndarray:
    """A kernel state for n modules with room for ``cap`` transmissions on air."""
    state = np.zeros(lib.ch_state_bytes(n, cap), dtype=np.uint8)
    lib.ch_init(state.ctypes.data, n, cap)
    return state


def _grown_state(lib: ctypes.CDLL, state: np.ndarray, n: int) -> np.ndarray:
    """The same state with twice the room on air."""
    cap = 2 * _state_cap(state)
    grown = np.zeros(lib.ch_state_bytes(n, cap), dtype=np.uint8)
    lib.ch_grow(state.ctypes.data, grown.ctypes.data, cap)
    return grown


class _Scratch:
    """The kernel's buffers for one channel state and generator, with their addresses."""

    def __init__(self, channel: IRChannel):
        n, p = channel.n, channel.params
        self.lib = _kernel()
        self.state, self.rng = channel._cstate, channel.rng
        cap = _state_cap(self.state)
        most = cap * n  # receptions one window can resolve
        self.pos = np.zeros((n, 2))
        self.z = _complex_xy(self.pos)  # a view: follows what is written into pos
        self.in_s, self.in_t = np.zeros(n, np.int64), np.zeros(n)
        self.par = np.array([p.tx_duration_s, p.sense_blind_s, p.backoff_max_s, p.loss_prob])
        unit = 1.0 if channel._unit_gain else 0.0
        est_par = np.array([p.touch_distance_mm, p.noise_std_mm, p.max_distance_mm, unit])
        self.est_par = est_par
        self.range = np.ascontiguousarray(channel.range_m, dtype=float)
        self.bias = np.ascontiguousarray(channel.pair_bias_mm, dtype=float)
        self.gain = np.ascontiguousarray(channel.gain, dtype=float)
        self.events = np.zeros(3 * n, np.int64)  # ch_event_t[n]: (t, seq, sender)
        self.ready = np.zeros(cap, np.int64)
        self.reached = np.zeros(n, np.int64)
        self.sent_s, self.sent_t = np.zeros(n, np.int64), np.zeros(n)
        self.air_s = np.zeros(cap, np.int64)
        self.diff, self.dist = np.zeros(cap * n, complex), np.zeros(cap * n)
        self.kept_s, self.kept_r = np.zeros(most, np.int64), np.zeros(most, np.int64)
        self.kept_d, self.kept_t = np.zeros(most), np.zeros(most)
        self.noise, self.est = np.zeros(most), np.zeros(most, np.int64)
        self.out = np.zeros(_N_OUT, np.int64)
        bitgen = self.rng.bit_generator.ctypes.bit_generator.value
        self.state_at, self.par_at = self.state.ctypes.data, self.par.ctypes.data
        self.in_s_at, self.in_t_at = self.in_s.ctypes.data, self.in_t.ctypes.data
        self.dist_at = self.dist.ctypes.data
        # what step_compiled_buffers leaves for the compiled runtime (twin/c/runtime.c)
        self.result_at = [
            a.ctypes.data for a in (self.sent_s, self.sent_t, self.kept_s, self.kept_r, self.est)
        ]
        at = [a.ctypes.data for a in (self.pos, self.range)]
        after = (self.events, self.sent_s, self.sent_t, self.air_s, self.out)
        self.tx_at = [*at, bitgen, *[a.ctypes.data for a in after]]
        self.resolve_at = [self.range.ctypes.data, bitgen] + [
            a.ctypes.data
            for a in (
                self.ready,
                self.reached,
                self.kept_s,
                self.kept_r,
                self.kept_d,
                self.kept_t,
                self.out,
            )
        ]
        self.estimates_at = [
            a.ctypes.data
            for a in (
                self.kept_s,
                self.kept_r,
                self.kept_d,
                self.noise,
                self.bias,
                self.gain,
                self.est_par,
                self.est,
            )
        ]


def _as_list(values: np.ndarray | list, dtype: type) -> list:
    """A flat Python list of ``values`` (lists pass through: the runtime's hot path)."""
    if isinstance(values, list):
        return values
    return np.asarray(values, dtype=dtype).reshape(-1).tolist()


def point_distance(a: complex, b: complex) -> float:
    """|a - b| of two positions x + iy as sqrt(dx*dx + dy*dy): IEEE-rounded on every CPU.

    Python's abs() of a complex is the C library's hypot and numpy's abs a SIMD kernel
    picked by CPU (with or without fused multiply-add); channel.c computes the same sum.
    """
    d = a - b
    return math.sqrt(d.real * d.real + d.imag * d.imag)


def distances_into(diff: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """|diff| of complex differences, element-wise, as ``point_distance`` (into ``out``)."""
    re, im = diff.real, diff.imag
    out = np.multiply(re, re, out=out)
    out += im * im
    return np.sqrt(out, out=out)


def _complex_xy(positions_xy_m: np.ndarray) -> np.ndarray:
    """(n,) complex x + iy of (n, 2) positions, as a view where it can."""
    return np.ascontiguousarray(positions_xy_m, dtype=float).view(np.complex128)[:, 0]
