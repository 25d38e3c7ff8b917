"""N-mode zero-vibration on-off commands (beyond the paper).

The accelerating impulse train is the convolution of two-impulse factors {0, d_j}, one per mode,
d_j = (2k_j+1) T_j/2 (cfstream.profiles.pulse_train): 2**F pulses of width U / 2**(F+1) start at the
subset sums of the F delays, the decelerating train follows at t9 = 2 x_d / (alpha U), and

    duration = t9 + sum(d) + U / 2**(F+1)

The odd multiples k_j are chosen to minimize the duration with no pulse overlap: the sorted
subset sums must be at least one pulse width apart (strictly for the ``exact`` policy, as in
the seed's Eq. (6); touching is allowed at a ``budget`` branch top). The paper's two-mode command
is the special case F = 2 that always puts mode 2's delay inside (t3 < t5); the search also
tries the other order, which can be much shorter.

Shared factors. A delay that is also an odd multiple of another mode's half period cancels
that mode too, so fewer factors suffice (e.g. w2 = 3 w1: d = T1/2 = 3 T2/2 cancels both).
Fewer factors means wider pulses and a shorter command. A factor counts as cancelling mode w
when 2 |cos(w d / 2)| <= SHARED_FACTOR_TOLERANCE; V(w) is that times the other factors (each
at most 2 in magnitude), so V stays below 2**(F+1) * 1e-12 < 1e-9. (Robust modes are not this
module's: the planner routes them to the robust design, cfstream.profiles.robust.)

The search is a branch and bound over the odd multiples, mode by mode (slowest first, whose
candidates are fewest). Each candidate is closed form; a partial choice is cut as soon as its
delay sum plus a lower bound on the delays still needed, or its smallest subset-sum gap, rules
out beating the best complete choice. The greedy nested solution (each delay past the sum of
the previous ones plus a pulse) is among the candidates, so the search never does worse.

Fuel policies. For one choice of delays (sum c, smallest gap g, F factors, pulse width
w = 1 / 2**(F+1) per unit fuel) the fuel may go up to g / w (pulses touching) and up to the
feasibility limit of profiles.branches (t9 >= t8); within that the duration falls with U. So
``exact`` scores each choice at U (strict gaps), and ``budget`` scores it at
min(cap, g / w, limit): the optimal multiples are piecewise constant in U, and the budget
optimum is the best choice at its own best fuel. The fuels ``exact`` accepts form one interval
(0, L); L, stated when a fuel is refused, is found by bisection with exact searches, the lower
end jumping to the limit of each choice found. All the searches of one plan share a budget of
MAX_CANDIDATES odd multiples tried (modes many decades apart would otherwise search for hours).
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from cfstream.errors import PlanError
from cfstream.profiles.branches import (
    Branch,
    FuelChoice,
    coast_start,
    duration,
    feasible_fuel_limit,
    fits,
    infeasible_fuel_error,
    max_fuel,
)
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.pulse_train import Factor, assemble
from cfstream.profiles.validate import (
    finite_duration,
    half_periods,
    nonzero,
    positive,
    sorted_modes,
)

#: A factor cancels a mode w when |1 + exp(j w d)| = 2 |cos(w d / 2)| is at most this.
SHARED_FACTOR_TOLERANCE = 1e-12

#: At most this many factors, one per mode (2**(F+1) pulses; the search's difference sets grow
#: as 3**F).
MAX_FACTORS = 6

#: Shared factors are anticipated (for bounding the search) up to this odd multiple.
SHARE_HORIZON = 999

#: Subset sums closer than this fraction of the longest half period count as colliding.
_COLLISION = 1e-9

#: The search gives up (PlanError) after trying this many odd multiples (3-30 us each), over
#: all the searches of one plan: a few seconds at most. Ordinary cases try tens to thousands;
#: refusing six modes' fuel (the largest-fuel bisection) up to about 70 000; modes six decades
#: apart over 1e5 (the two-mode closed form plans those at once).
MAX_CANDIDATES = 200_000


@dataclass(frozen=True)
class MultiModeCommand:
    """A multi-mode command with the choices behind it.

    ``factors`` are the two-impulse factors (ascending delay); ``modes`` the design modes
    (rad/s, ascending).
    """

    command: OnOffCommand
    fuel: float
    modes: tuple[float, ...]
    factors: tuple[Factor, ...]


def pulse_width(factor_count: int) -> float:
    """Pulse width per unit fuel for F factors: 2**(F+1) pulses share the fuel U."""
    return 1.0 / 2.0 ** (factor_count + 1)


def cancelled_modes(delay: float, modes: Sequence[float], owner: int) -> tuple[int, ...]:
    """Indices of the modes the factor {0, delay} cancels: ``owner``, whose odd multiple the
    delay is, and any other within SHARED_FACTOR_TOLERANCE.

    The owner counts by construction: its own test would fail from rounding alone once the
    multiple passes about a thousand (w d = (2k+1) pi is then computed to (2k+1) pi eps), and
    the search would stack further factors on a mode already cancelled."""
    return tuple(i for i, w in enumerate(modes)
                 if i == owner or 2.0 * abs(math.cos(0.5 * w * delay)) <= SHARED_FACTOR_TOLERANCE)


def _branch(c: float, gap: float, factor_count: int) -> Branch:
    """The fuel range of one choice of delays: up to the fuel at which pulses touch."""
    width = pulse_width(factor_count)
    return Branch(0.0, gap / width, c, width, ())


# -- objectives -------------------------------------------------------------------------------
#
# Each objective scores a complete choice (delay sum c, smallest subset-sum gap g, F factors)
# and gives two cuts for a partial one with at most f_max factors once complete: ``bound(c)``,
# a lower bound on the score of every completion (non-decreasing in c), and ``required_gap``,
# the smallest gap a completion needs to beat ``best``.


@dataclass(frozen=True)
class _Exact:
    """Shortest command using exactly ``fuel`` (pulses strictly apart, t9 >= t8)."""

    fuel: float
    alpha: float
    distance: float

    def bound(self, c: float, f_max: int) -> float:
        t9 = coast_start(self.fuel, self.alpha, self.distance)
        t8 = c + pulse_width(f_max) * self.fuel
        return math.inf if t8 > t9 else t9 + t8

    def required_gap(self, c: float, f_max: int, best: float) -> float:
        return pulse_width(f_max) * self.fuel

    def score(self, c: float, gap: float, factor_count: int) -> tuple[float, FuelChoice]:
        branch = _branch(c, gap, factor_count)
        choice = FuelChoice(self.fuel, branch, at_branch_top=False)
        if self.fuel >= branch.high or not fits(c, branch.width, self.fuel, self.alpha,
                                                self.distance):  # Eq. (6), t9 >= t8
            return math.inf, choice
        return duration(branch, self.fuel, self.alpha, self.distance), choice


@dataclass(frozen=True)
class _Budget:
    """Shortest command with fuel at most ``cap`` (pulses may touch)."""

    cap: float
    alpha: float
    distance: float

    def bound(self, c: float, f_max: int) -> float:
        # Fuel beyond the cap or the feasibility limit is out; below it the duration falls
        # with U (profiles.branches), so the best completion is no faster than at that fuel.
        branch = _branch(c, math.inf, f_max)
        fuel = min(self.cap, feasible_fuel_limit(branch, self.alpha, self.distance))
        return duration(branch, fuel, self.alpha, self.distance)

    def required_gap(self, c: float, f_max: int, best: float) -> float:
        # Beating ``best`` needs t9(U) < best - c, i.e. U > 2 x_d / (alpha (best - c)).
        return pulse_width(f_max) * 2.0 * self.distance / (self.alpha * (best - c))

    def score(self, c: float, gap: float, factor_count: int) -> tuple[float, FuelChoice]:
        branch = _branch(c, gap, factor_count)
        limit = feasible_fuel_limit(branch, self.alpha, self.distance)
        fuel = min(self.cap, branch.high, limit)
        choice = FuelChoice(fuel, branch, at_branch_top=fuel == branch.high and fuel < limit)
        return duration(branch, fuel, self.alpha, self.distance), choice


# -- the search -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Result:
    score: float
    choice: FuelChoice
    factors: tuple[tuple[int, int, float], ...]  # (owner mode index, multiple, delay)


def _odd_multiple_at_least(half: float, bound: float, above: int) -> int:
    """Smallest k > ``above`` with (2k+1) * half >= bound."""
    return max(above + 1, math.ceil((half_periods(bound, half) - 1.0) / 2.0))


def _allowed_delays(half: float, differences: list[float], gap: float
                    ) -> Iterator[tuple[int, float, float]]:
    """Odd multiples (k, d) of ``half``, ascending, whose new subset sums stay at least
    ``gap`` from the old ones: |d - D| >= gap for D = 0 and every positive difference D of the
    current subset sums. Also yields the distance to the nearest such D."""
    k = _odd_multiple_at_least(half, gap, -1)
    while True:
        d = (2 * k + 1) * half
        if math.ulp(d) > 1e-6 * half:  # w d is off by more than 3e-6 rad: it cancels nothing
            raise PlanError("modes", f"a mode with half period {half:.3g} s is too fast for "
                                     f"delays of {d:.3g} s: double precision cannot place them")
        j = bisect.bisect_left(differences, d)
        below = differences[j - 1] if j else 0.0
        if d - below < gap:
            k = _odd_multiple_at_least(half, below + gap, k)
            continue
        above = differences[j] - d if j < len(differences) else math.inf
        if above < gap:
            k = _odd_multiple_at_least(half, differences[j] + gap, k)
            continue
        yield k, d, min(d - below, above)
        k += 1


def _with_delay(differences: list[float], d: float) -> list[float]:
    """Positive differences of the subset sums S | (S + d), given those of S."""
    signed = [-x for x in differences] + [0.0] + differences
    return sorted({x for s in signed for x in (s, s + d, s - d) if x > 0.0})


def _near_odd_fraction(ratio: float, horizon: int) -> bool:
    """Whether q * ratio is within rounding of an odd p for some odd q <= ``horizon``: then
    the factor (q) T/2 of the faster mode equals (p) T/2 of the slower, and the two can share.

    The tolerance (1e-12 plus rounding) is wider than cancelled_modes' (|q ratio - p| <= 3e-13)
    and far below 1 / (2 q), so by Legendre's theorem p / q is a convergent of the continued
    fraction of ``ratio``; those are walked with exact integers."""
    num, den = ratio.as_integer_ratio()
    p_prev, q_prev, p, q = 0, 1, 1, 0
    while den:
        whole, (num, den) = num // den, (den, num % den)
        p_prev, q_prev, p, q = p, q, whole * p + p_prev, whole * q + q_prev
        if q > horizon:
            return False
        if abs(q * ratio - p) <= 1e-12 + 1e-14 * q * ratio:
            return p % 2 == 1 and q % 2 == 1
    return False


def _sharing_groups(modes: tuple[float, ...]) -> list[int]:
    """A group label per mode: modes that could share a factor with an odd multiple up to
    SHARE_HORIZON are in one group."""
    group = list(range(len(modes)))
    for i, j in itertools.combinations(range(len(modes)), 2):
        if (_near_odd_fraction(modes[j] / modes[i], SHARE_HORIZON)
                or _near_odd_fraction(modes[i] / modes[j], SHARE_HORIZON)):
            old, new = group[j], group[i]
            group = [new if g == old else g for g in group]
    return group


class _SearchExhausted(PlanError):
    """The searches of one plan tried more than MAX_CANDIDATES odd multiples."""


class _Tries:
    """The odd multiples tried so far by one plan's searches, against MAX_CANDIDATES."""

    def __init__(self) -> None:
        self.count = 0

    def spend(self, modes: tuple[float, ...]) -> None:
        self.count += 1
        if self.count > MAX_CANDIDATES:
            raise _SearchExhausted("modes", f"the search over odd multiples tried more than "
                                     f"{MAX_CANDIDATES} of them (modes "
                                     f"{', '.join(f'{w:.6g}' for w in modes)} rad/s); give "
                                     f"fewer modes, less fuel, or use the closed-form profile")


class _Search:
    """Branch and bound over the odd multiples; a factor must cancel every mode.

    Modes are visited slowest first. A node is cut when the delay sum so far plus a lower bound
    on the delays still needed (``_rest``) cannot beat the best complete choice, or when its
    smallest subset-sum gap is already too small (gaps only shrink as factors are added).
    """

    def __init__(self, modes: tuple[float, ...], objective: _Exact | _Budget,
                 tries: _Tries) -> None:
        self.modes, self.objective, self.tries = modes, objective, tries
        self.halves = [math.pi / w for w in modes]
        self.order = sorted(range(len(modes)), key=lambda i: -self.halves[i])
        self.groups = _sharing_groups(modes)
        self.collision = _COLLISION * max(self.halves)
        self.best: _Result | None = None

    def run(self) -> _Result | None:
        self._visit((), 0.0, math.inf, [], frozenset())
        return self.best

    def _best_score(self) -> float:
        return self.best.score if self.best is not None else math.inf

    def _rest(self, covered: frozenset[int]) -> float:
        """Lower bound on the sum of the delays still to add. A mode j not yet cancelled needs
        an odd multiple of T_j/2, at least T_j/2; one factor serves several modes only within
        a sharing group, unless its multiple exceeds SHARE_HORIZON."""
        short = [j for j in range(len(self.modes)) if j not in covered]
        if not short:
            return 0.0
        per_mode = {j: self.halves[j] for j in short}
        per_group: dict[int, float] = {}
        for j, value in per_mode.items():
            per_group[self.groups[j]] = max(per_group.get(self.groups[j], 0.0), value)
        beyond_horizon = SHARE_HORIZON * min(self.halves[j] for j in short)
        return max(max(per_mode.values()), min(sum(per_group.values()), beyond_horizon))

    def _visit(self, chosen: tuple[tuple[int, int, float], ...], c: float, gap: float,
               differences: list[float], covered: frozenset[int]) -> None:
        objective = self.objective
        short = [i for i in self.order if i not in covered]
        if not short:
            score, choice = objective.score(c, gap, len(chosen))
            if score < self._best_score():
                self.best = _Result(score, choice, chosen)
            return
        i = short[0]
        f_max = len(chosen) + len(short)
        needed = max(objective.required_gap(c, f_max, self._best_score()), self.collision)
        for k, d, nearest in _allowed_delays(self.halves[i], differences, needed):
            if objective.bound(c + d, f_max) >= self._best_score():
                break
            self.tries.spend(self.modes)
            new_gap = min(gap, nearest)
            if new_gap < objective.required_gap(c + d, f_max, self._best_score()):
                continue
            new_covered = covered | set(cancelled_modes(d, self.modes, i))
            if objective.bound(c + d + self._rest(new_covered), f_max) >= self._best_score():
                continue
            self._visit((*chosen, (i, k, d)), c + d, new_gap, _with_delay(differences, d),
                        new_covered)


#: Halvings of a refused fuel before giving up on finding one that works (2**-1100 is below
#: the smallest double).
_HALVINGS = 1100


def _largest_fuel(modes: tuple[float, ...], alpha: float, distance: float, refused: float,
                  tries: _Tries) -> FuelChoice:
    """The largest fuel the exact policy accepts.

    A choice of delays works for every fuel below its own limit min(g / w, feasibility limit),
    so the fuels that work form one interval (0, L). Halve the refused fuel until one works,
    then bisect: the lower end jumps to the limit of the choice found there, the upper end is
    the smallest fuel found not to work, until they are 1e-12 apart."""
    def shortest(fuel: float) -> _Result | None:
        result = _Search(modes, _Exact(fuel, alpha, distance), tries).run()
        return result if result is not None and math.isfinite(result.score) else None

    def limit_of(result: _Result) -> FuelChoice:
        branch = result.choice.branch
        limit = feasible_fuel_limit(branch, alpha, distance)
        return FuelChoice(min(branch.high, limit), branch, at_branch_top=branch.high <= limit)

    # Every command accelerates for U/2 before t9 = 2 x_d / (alpha U): U <= 2 sqrt(x_d / alpha).
    fails = max_fuel(alpha, distance)
    works = min(refused, fails)
    found = None
    for _ in range(_HALVINGS):
        finite_duration(coast_start(works, alpha, distance))  # else no fuel is small enough
        if (found := shortest(works)) is not None or works < 1e-300:
            break
        fails, works = works, 0.5 * works
    if found is None:
        raise PlanError("fuel", f"no fuel down to {works:.3g} s moves {distance:g}")
    # Bisect between a fuel that works and one that does not; a command found at a fuel works
    # up to its own limit, so the lower end jumps there.
    best = limit_of(found)
    while best.fuel * (1.0 + 1e-12) < fails:
        middle = max(0.5 * (best.fuel + fails), best.fuel * (1.0 + 1e-12))
        if (found := shortest(middle)) is None:
            fails = middle
        else:
            best = max(best, limit_of(found), key=lambda choice: choice.fuel)
    return best


# -- public builder ---------------------------------------------------------------------------


def _factor_names(modes: tuple[float, ...], picks: tuple[tuple[int, int, float], ...]
                  ) -> tuple[Factor, ...]:
    """Factors named k1, k2, ... after their mode's position, in ascending delay."""
    return tuple(Factor(f"k{owner + 1}", modes[owner], k, d,
                        tuple(modes[j] for j in cancelled_modes(d, modes, owner)))
                 for owner, k, d in sorted(picks, key=lambda p: p[2]))


def multi_mode(
    modes: Sequence[float], fuel: float, alpha: float, distance: float, *, budget: bool = False,
) -> MultiModeCommand:
    """The shortest zero-vibration on-off command for any number of modes.

    Parameters
    ----------
    modes : sequence of float
        Design modes (rad/s), distinct and positive; sorted here.
    fuel : float
        On-time U (s): used exactly, or as a cap when ``budget``.
    alpha, distance : float
        Acceleration magnitude and move distance (negative: the mirrored move).
    budget : bool
        Return the fastest command with fuel at most ``fuel``.

    Raises
    ------
    PlanError
        Fuel too large for the distance (the message states the largest that works), more than
        MAX_FACTORS modes, or a search that tries more than MAX_CANDIDATES odd multiples (modes
        many decades apart).

    Examples
    --------
    The paper's case at U = 6: the seed takes 22.26 s (mode 2's delay inside); putting mode 1's
    delay inside instead is shorter.

    >>> mm = multi_mode([math.sqrt(2), 4.4 * math.sqrt(2)], 6.0, 0.5, 20.0)
    >>> [(f.name, f.multiple) for f in mm.factors], round(mm.command.duration, 2)
    ([('k1', 0), ('k2', 3)], 19.84)
    """
    modes = sorted_modes(modes)
    fuel, alpha = positive("fuel", fuel), positive("alpha", alpha)
    distance = nonzero("distance", distance)
    if len(modes) > MAX_FACTORS:
        raise PlanError("modes", f"multi-mode takes at most {MAX_FACTORS} modes (a factor "
                                 f"each), got {len(modes)}")
    span = abs(distance)
    finite_duration(coast_start(fuel, alpha, span))  # a budget's own fuel only lengthens t9
    objective = _Budget(fuel, alpha, span) if budget else _Exact(fuel, alpha, span)
    tries = _Tries()
    # No rest-to-rest on-off command uses more than 2 sqrt(x_d / alpha) (bang-coast-bang's).
    too_much = not budget and fuel >= max_fuel(alpha, span)
    result = None if too_much else _Search(modes, objective, tries).run()
    if result is None or not math.isfinite(result.score):
        try:
            largest = _largest_fuel(modes, alpha, span, fuel, tries)
        except _SearchExhausted:
            raise PlanError("fuel", f"{fuel:g} s is too much for a move of {span:g}; the "
                                    f"largest fuel that works was not found within "
                                    f"{MAX_CANDIDATES} odd multiples (the closed-form profile "
                                    f"states it for two modes)") from None
        raise infeasible_fuel_error(fuel, distance, largest)
    factors = _factor_names(modes, result.factors)
    delays = tuple(f.delay for f in factors)
    used = result.choice.fuel
    command = assemble(delays, pulse_width(len(delays)), used, alpha, distance)
    return MultiModeCommand(command, used, modes, factors)
