"""When the runner clones and measures: the one sample-grid decision both block loops follow.

Why a module of its own: the numpy reference loop and the compiled loop of
:mod:`.runner` must clone and measure at the same samples for their results to agree, so the
decision is made here once and both consume it, rather than each carrying a copy.

The grid (DESIGN.md): a block ends every ``clone_every`` samples (counted from the start
sample) and clones the state there; at every multiple of ``update_every`` at least ``window``
samples in, the source is asked for the displacement between the clones ``i = b - window``
and ``b``. Clone slots are a ring of ``n_clones``: sample ``b`` goes to slot
``(b // clone_every) % n_clones``, the layout of :meth:`.ekf.CloningEkf.slot_of`.
"""

from __future__ import annotations

from .ekf import EkfConfig

NONE = (-1, -1, -1)
"""What :meth:`Schedule.at` returns for a block end that neither clones nor measures."""


class Schedule:
    """The clone / measure decision at each block end ``b`` (a local sample index)."""

    def __init__(self, config: EkfConfig, measures: bool):
        self.step, self.upd, self.win = int(config.clone_every), int(config.update_every), int(config.window)
        self.n_slots = config.n_clones
        self.measures = measures  # a source is attached

    def next_end(self, a: int, last: int) -> int:
        """The end of the block that starts at ``a`` in a stream whose last sample is ``last``."""
        return min(a + self.step, last)

    def at(self, b: int) -> tuple[int, int, int]:
        """``(slot, i, slot_i)``: the clone slot that sample ``b`` is cloned into (-1: no clone,
        a partial block at the end of the stream) and, when a measurement between clones ``i``
        and ``b`` is due, ``i`` and its slot (else -1, -1)."""
        step = self.step
        if b % step:
            return NONE
        slot = (b // step) % self.n_slots
        if self.measures and b % self.upd == 0 and b >= self.win:
            i = b - self.win
            return slot, i, (i // step) % self.n_slots
        return slot, -1, -1
