"""What a firmware runtime changes as its modules tick, in the one form both runtimes use.

The Python runtime (twin/firmware.py) reads and writes :class:`RuntimeState`; the
compiled one (twin/compiled_runtime.py) loads it into C arrays and stores it back,
and ``get_state`` copies it. Keeping it apart keeps the two runtimes from importing
each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

MESSAGE_BYTES = 9  # kilolib message_t data bytes (spec 1.1)
IR, ARK, TX_OK = (
    0,
    1,
    2,
)  # kinds of an inbox item: (IR, data, distance_mm), (ARK, message), (TX_OK,)


@dataclass
class RuntimeState:
    """Every evolving field of a firmware runtime but the modules' own (controllers,
    ModuleFirmware) and the channel's; lists are indexed by module (0-based)."""

    tx_due: list[int]  # the tick at which each module's next transmit offer is due
    started: list[bool]  # setup has run
    inbox: list[list[tuple]]  # what each module's next tick delivers
    tx_bytes: list[bytes | None]  # the last message each offered
    tx_offer: list[tuple[int, float] | None]  # (tick, time) of the offer on the air, or None
    wake: list[int]  # first tick at which loop() must run (-1: every tick)
    due: list[int]  # first tick to run: min(wake, transmit due); -1: every tick
    listens: list[frozenset[int] | None]  # sender IDs heard (listens_to); None: all
    time_s: float = 0.0  # everything due at or before this time has run
    offers_m: list[int] = field(default_factory=list)  # this window's offers: modules ...
    offers_t: list[float] = field(default_factory=list)  # ... and times
    slot: int = -1  # the channel window under way
    slot_end_s: float = 0.0
    slot_times: list[float] = field(default_factory=list)  # the window's ticks: times ...
    slot_modules: list[int] = field(default_factory=list)  # ... and modules, in time order
    cursor: int = 0  # the window's ticks before it have run
    duty_dirty: list[int] = field(default_factory=list)  # motors changed since the last report
    spin_ends: list[tuple[float, int]] = field(default_factory=list)  # heap: (spin-up end, m)
    duty_reported: list[tuple[int, int] | None] | None = None  # last duties reported; None: all

    @classmethod
    def start(cls, tx_due: list[int]) -> RuntimeState:
        """The state before the first tick, for modules whose first offers are ``tx_due``."""
        n = len(tx_due)
        return cls(
            tx_due=list(tx_due),
            started=[False] * n,
            inbox=[[] for _ in range(n)],
            tx_bytes=[None] * n,
            tx_offer=[None] * n,
            wake=[-1] * n,
            due=[-1] * n,
            listens=[None] * n,
        )
