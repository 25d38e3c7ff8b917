"""Pulse trains built from two-impulse factors: the structure every closed form here shares.

A factor {0, d} (two unit impulses, d apart) has the transform 1 + exp(j w d), which is zero at
every w with w d an odd multiple of pi: the factor cancels each mode whose half period T/2 = pi/w
divides d an odd number of times. Convolving F factors gives 2**F impulses at the subset sums of
the delays; convolving that with one rectangular pulse of width ``width * U`` gives the
accelerating train, and the decelerating train is the same negated and shifted by t9 (Eqs. (8),
(13), (14) for the paper's two factors). The whole command's step transform is therefore

    (1 - exp(j w tau)) * prod_j (1 + exp(j w d_j)) * (1 - exp(j w t9))

so V(w) is zero at every mode some factor cancels.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from cfstream.profiles.branches import coast_start
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.validate import resolvable


class Factor(NamedTuple):
    """One two-impulse factor {0, delay} of the accelerating impulse train.

    ``delay = (2 * multiple + 1) * pi / mode``: an odd multiple of the half period of ``mode``
    (rad/s). ``name`` is how a reader refers to the multiple (the paper's ``m`` and ``n``, or
    ``k1``, ``k2``, ... per mode). ``cancels`` lists every design mode (rad/s) the factor zeroes,
    ``mode`` among them; more than one when the delay is also an odd multiple of another mode's
    half period.

    A NamedTuple rather than a frozen dataclass: as immutable, and a third of the cost to
    build (every plan builds one per mode).
    """

    name: str
    mode: float
    multiple: int
    delay: float
    cancels: tuple[float, ...]


def odd_multiple_delay(mode: float, multiple: int) -> float:
    """(2k+1) T/2 = (2k+1) pi / w: the delay of a factor cancelling ``mode`` (rad/s)."""
    return (2 * multiple + 1) * math.pi / mode


def subset_sums(delays: tuple[float, ...]) -> list[float]:
    """Start times of the accelerating pulses: all subset sums of ``delays`` (2**F of them),
    in convolution order (not sorted)."""
    starts = [0.0]
    for d in delays:
        starts = starts + [s + d for s in starts]
    return starts


def assemble(
    delays: tuple[float, ...], width: float, fuel: float, alpha: float, distance: float
) -> OnOffCommand:
    """The rest-to-rest command of a pulse train: accelerating pulses of width ``width * U`` at
    the subset sums of ``delays``, decelerating pulses the same train shifted by
    t9 = 2 |x_d| / (alpha U) (Eqs. (8), (13), (14)); ``distance < 0`` mirrors the move.

    ``width`` is the pulse width per unit fuel, 1 / 2**(F+1) for F delays, so the 2**(F+1)
    pulses use exactly U seconds of on-time.
    A move whose pulses are too short to place within its duration, or whose t9 overflows, is
    refused (PlanError naming the fuel or the distance; cfstream.profiles.validate.resolvable).

    >>> c = assemble((1.0,), 0.25, 2.0, 1.0, 4.0)
    >>> c.switch_times, c.levels
    ((0.0, 0.5, 1.0, 1.5, 4.0, 4.5, 5.0, 5.5), (1, 0, 1, 0, -1, 0, -1, 0))
    """
    starts = sorted(subset_sums(delays))
    t9 = float(coast_start(fuel, alpha, abs(distance)))
    tau = float(width * fuel)
    resolvable(tau, t9 + starts[-1] + tau, starts[-1])
    all_starts = starts + [t9 + s for s in starts]
    sign = 1 if distance > 0 else -1  # the mirrored move: every level negated
    signs = [sign] * len(starts) + [-sign] * len(starts)
    if t9 > starts[-1]:
        # The usual case (the builders refuse t9 < t8): the decelerating train follows the
        # accelerating one, so the starts already ascend and need no sort of 2**(F+1) pulses.
        return OnOffCommand.from_pulse_train(all_starts, tau, signs, alpha)
    return OnOffCommand.from_pulses(all_starts, [tau] * len(all_starts), signs, alpha)
