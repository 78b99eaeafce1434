"""The MD's event loop compiled with numba (``engine="numba"``, the default on a CPU).

The algorithm of :mod:`.jax_engine` on the same state arrays, piece by piece: ``_event`` is
``next_event``, ``_collide`` is ``collision`` with its writes, ``_cross`` is ``crossing`` with
its writes, ``_predict`` and ``_climb`` are ``predict`` and ``_repredict``. The package
docstring states the contract the two keep (the same events), which a test checks. Same state
arrays: the cell slots, one earliest event per particle (a collision, made stale by the
partner's collision counter, or the crossing of a cell wall), the same floating-point
operations and tie-breaking (first minimum), so both engines process the same events in the
same order and reach the same particle states to round-off. Each replica runs its events one
after the other, the replicas in parallel threads (``prange``). What makes it faster than the
JAX loop, beyond running one event at a time without padding:

- a loop reads only the occupied slots of a cell (``used``: the slots up to its last member);
- the earliest event comes from a tournament tree over the particles, not block minima;
- each particle also keeps its earliest predicted collision (``col_*``), so after a crossing
  only the 3 cells that enter its 3 × 3 block are searched (the particles of the other 6 that
  have changed their motion since have predicted again themselves). The stored events may
  then differ from the JAX loop's (a kept prediction can have gone stale), never the events
  processed. A call starts from the state's events: a particle whose event is a collision
  keeps it as its earliest collision, the others search all 9 cells at their next crossing;
- after a collision of two particles in the same cell, one pass over the 9 cells predicts
  both (the slots are read once, in the order of each one's own search);
- the nearest image is a comparison (|dx| ≤ L always, so it equals dx − L·rint(dx/L));
- the pieces of an event are inlined into one loop without reference counting, and the choices
  that are random (which slot holds the earliest partner, which child of a tree node wins) are
  selects, not branches.

At the end of each sampling interval the loop records what the observables need: the tracers'
unwrapped positions and velocities, the means ⟨v²⟩, ⟨v⁴⟩ (gas) and ⟨v²⟩ (tracers) (sums that the
collisions keep up to date, summed afresh at the start of each call) and, at time origins, the
radial profiles (:func:`.kernels.profile`), which :func:`.kernels.record` adds to the MSD,
the VACF, the running sums and the profiles (in JAX, for both engines); after the last
interval it synchronises the clocks as :func:`.jax_engine.sync` does.

One difference, for invalid runs only: a cell overflow stops its replica (counted in
``overflow``; ``md.run`` then raises), where the JAX loop goes on with the particle lost.

Between walls in gravity (``Config.walls``, which only this engine runs: see
:func:`.jax_engine.periodic_only`) the same loop takes the other branch of each piece, the
same for every particle of a run (so always predicted): flights in y are parabolas, the
crossings in y and the hits of the walls quadratics (:mod:`.geometry`), a hit of a wall is a
fourth kind of event (``_bounce``), the y separation is not imaged. Speeds change in flight,
so the means are summed afresh at each sample, and each sample also adds its histogram in y
(``_column``) to the profiles (:class:`.state.Column`). Without a JAX loop to check it event
for event, ``tests/test_gravity.py`` checks it against closed forms and conserved energy.
"""

import dataclasses
import functools
from collections import namedtuple

import jax
import jax.numpy as jnp
import numba
import numpy as np

from ...collisions import impulse
from .. import numba_views
from ..driver import flatten_batch, unflatten_batch
from . import geometry
from .kernels import neighbours, record
from .state import Config, Health, State, Tally, cloud_centres

# No reference counting (``_nrt=False``; these functions allocate nothing): numba increfs and
# decrefs each array it takes out of a state tuple with an out-of-line call, in pairs that its
# pruning leaves in branchy loops, and those calls cost more than the event's arithmetic.
_jit = functools.partial(numba.njit, cache=True, error_model="numpy", _nrt=False)
_inline = _jit(inline="always")  # inlined by numba: the pieces of an event make one loop
_impulse = _inline(impulse)  # the one collision rule, Eq. (2.2.1bis)
# the one free flight and box (.geometry), compiled for scalars
_drift = _inline(geometry.drift)
_image = _inline(geometry.image_scalar)  # |d| ≤ L always here
_wall = _inline(geometry.exit_time_scalar)
_cell_step = _inline(geometry.cell_step)
_fall = _inline(geometry.fall)  # between walls, in gravity
_fall_speed = _inline(geometry.fall_speed)
_rise_time = _inline(geometry.rise_time_scalar)
_fall_time = _inline(geometry.fall_time_scalar)
WALL = 3  # the kind of event of a wall of the box (.kernels.WALL)
# one replica's counts (``tally``): the Tally fields that count (a collision of pair kind k
# counts in column k), then the Health fields; and its floats (``scalars``): the virial, the
# clock, and the running Σv², Σv⁴ (gas) and Σv² (tracers) of _moments
_SCALARS = ("virial", "clock", "sum_v2", "sum_v4", "sum_v2_tracers")
VIRIAL, CLOCK, SUM_V2, SUM_V4, SUM_V2_TRACERS = range(len(_SCALARS))
_TALLY = tuple(f for f in numba_views.leaves(Tally) if f not in _SCALARS)
_HEALTH = tuple(numba_views.leaves(Health))
assert _TALLY[:3] == ("collisions_gg", "collisions_tg", "collisions_tt")  # pair kinds 0, 1, 2
_COLUMN = {f: i for i, f in enumerate(_TALLY + _HEALTH)}
CROSSINGS, STALE, WALLS = _COLUMN["crossings"], _COLUMN["stale"], _COLUMN["walls"]
OVERFLOWS, STALLS = _COLUMN["overflow"], _COLUMN["stalls"]
DONE, EVENT, OVERFLOW = 0, 1, 2
UNKNOWN = -2  # col_partner of a particle whose earliest collision is not known
ALL = np.arange(9)  # the 3 × 3 cells around a cell, in the order of neighbours()
NEW = np.array([[0, 3, 6], [2, 5, 8], [0, 1, 2], [6, 7, 8]])  # entered by a move -x, +x, -y, +y

# one replica's arrays: views of the batch's particles and events (VIEWS), and the loop's own
VIEWS = numba_views.leaves(State, ("particles", "events"), {"events": "ev_"})
_OWN = ("used", "tree_t", "tree_b", "col_time", "col_partner", "col_count", "tally", "scalars")
Replica = namedtuple("Replica", [*VIEWS, *_OWN])
_row = numba_views.row(Replica)
# G, L, a: the cells, side and cell side along x; Gy, H, ay along y (= G, L, a in the
# periodic box); walls: Config.walls (then the y separation is not imaged); grav: Model.gravity
Geometry = namedtuple("Geometry", "N G L a Gy H ay nbr contact alphas deltas mass_ratio walls grav")


@_inline
def _motion(s, g, k, t):
    """Particle ``k``'s cell, position at time t and velocity at time t."""
    C, slots = s.members.shape[1], s.slots
    c, sk = s.cell[k], min(s.slot[k], C - 1)
    vx, vy, dt = slots[c, sk, 2], slots[c, sk, 3], t - slots[c, sk, 4]
    x = _drift(slots[c, sk, 0], vx, dt)
    if g.walls:
        return c, x, _fall(slots[c, sk, 1], vy, dt, g.grav), vx, _fall_speed(vy, dt, g.grav)
    return c, x, _drift(slots[c, sk, 1], vy, dt), vx, vy


@_inline
def _hit(s, g, nc, m, t, k, x, y, vx, vy):
    """When the particle in slot ``m`` of cell ``nc`` would touch particle ``k`` (at x, y with
    velocity vx, vy at time t): inf if they do not approach (or the slot is empty)."""
    slots = s.slots
    j = s.members[nc, m]
    tr = t - slots[nc, m, 4]
    dx = _image(_drift(slots[nc, m, 0], slots[nc, m, 2], tr) - x, g.L)
    if g.walls:  # the same for every slot: a branch that is always predicted
        dy = _fall(slots[nc, m, 1], slots[nc, m, 3], tr, g.grav) - y
        uy = _fall_speed(slots[nc, m, 3], tr, g.grav) - vy
    else:
        dy = _image(_drift(slots[nc, m, 1], slots[nc, m, 3], tr) - y, g.L)
        uy = slots[nc, m, 3] - vy
    ux = slots[nc, m, 2] - vx
    du = dx * ux + dy * uy
    sig = g.contact[(k >= g.N) + (j >= g.N)]
    c2 = dx * dx + dy * dy - sig * sig
    disc = du * du - (ux * ux + uy * uy) * c2
    # every slot computed, the earliest kept by selects: which slots hold an approaching
    # partner is random, and mispredicted branches cost more than the arithmetic
    t_hit = t + max(c2 / (-du + np.sqrt(max(disc, 0.0))), 0.0)
    return t_hit if (du < 0) & (disc > 0) & (j >= 0) & (j != k) else np.inf


@_inline
def _settle(s, g, k, t, c, x, y, vx, vy, best, partner, found):
    """Particle ``k``'s earliest collision (``best`` with ``partner``, new if ``found``) and
    earliest event: that collision, the crossing of a wall of its cell ``c`` or (between
    walls) a hit of a wall of the box; x, y, vx, vy at time t."""
    if found:
        s.col_count[k] = s.count[partner]
    s.col_time[k], s.col_partner[k] = best, partner
    kind, t_min = 0, best
    wx = t + _wall(x - (c % g.G) * g.a, vx, g.a)
    if g.walls:  # parabolic flights (.geometry's root choice)
        qy, r = y - (c // g.G) * g.ay, 0.5 * g.contact[2 if k >= g.N else 0]
        wy = t + min(_rise_time(g.ay - qy, vy, g.grav), _fall_time(qy, vy, g.grav))
        ww = t + min(_rise_time(g.H - r - y, vy, g.grav), _fall_time(y - r, vy, g.grav))
    else:
        wy, ww = t + _wall(y - (c // g.G) * g.a, vy, g.a), np.inf
    if wx < t_min:
        kind, t_min = 1, wx
    if wy < t_min:
        kind, t_min = 2, wy
    if ww < t_min:
        kind, t_min = WALL, ww
    s.ev_time[k], s.ev_kind[k] = t_min, kind
    s.ev_partner[k] = partner if kind == 0 else -1
    s.ev_partner_count[k] = s.col_count[k]


@_inline
def _predict(s, g, k, t, cells):
    """The earliest event of particle ``k`` from time ``t`` (:func:`.kernels.predict`): its
    earliest collision with the particles of the neighbour cells ``cells`` (indices into the
    3 × 3 block) — all 9, or after a crossing the 3 new ones, against the earliest collision
    found before (a partner whose motion has changed since then has predicted again itself;
    the caller passes all 9 where that one is ``UNKNOWN``) — or the crossing of a wall of its
    cell."""
    c, x, y, vx, vy = _motion(s, g, k, t)
    if cells.shape[0] == 9:
        s.col_time[k], s.col_partner[k] = np.inf, -1
    best, partner, found = s.col_time[k], s.col_partner[k], False
    for q in cells:
        nc = g.nbr[c, q]
        for m in range(s.used[nc]):
            t_hit = _hit(s, g, nc, m, t, k, x, y, vx, vy)
            take = t_hit < best
            best = t_hit if take else best
            partner = s.members[nc, m] if take else partner
            found |= take
    _settle(s, g, k, t, c, x, y, vx, vy, best, partner, found)


@_inline
def _predict_pair(s, g, i, j, t):
    """:func:`_predict` of i and of j over all 9 cells, i and j in the same cell: one pass over
    the slots for both (in the same order, so the same first minimum)."""
    c, xi, yi, vxi, vyi = _motion(s, g, i, t)
    _, xj, yj, vxj, vyj = _motion(s, g, j, t)
    bi, pi, fi, bj, pj, fj = np.inf, -1, False, np.inf, -1, False
    for q in range(9):
        nc = g.nbr[c, q]
        for m in range(s.used[nc]):
            ti = _hit(s, g, nc, m, t, i, xi, yi, vxi, vyi)
            tj = _hit(s, g, nc, m, t, j, xj, yj, vxj, vyj)
            n = s.members[nc, m]
            take_i, take_j = ti < bi, tj < bj
            bi, pi, fi = (ti, n, True) if take_i else (bi, pi, fi)
            bj, pj, fj = (tj, n, True) if take_j else (bj, pj, fj)
    _settle(s, g, i, t, c, xi, yi, vxi, vyi, bi, pi, fi)
    _settle(s, g, j, t, c, xj, yj, vxj, vyj, bj, pj, fj)


@_inline
def _climb(s, k):
    """Refresh the tournament tree above particle ``k``: each node holds the earliest event of
    its leaves, a tie going to the left (the first minimum, as :func:`.jax_engine.next_event`'s
    argmin over blocks then within the block)."""
    node = s.tree_t.shape[0] // 2 + k
    t, b = s.ev_time[k], k
    s.tree_t[node], s.tree_b[node] = t, b
    while node > 1:
        # the winner so far stays in registers, the sibling is read, and which of them wins
        # (random) is a select, not a branch
        ts, bs = s.tree_t[node ^ 1], s.tree_b[node ^ 1]
        take = (ts < t) | ((ts == t) & (node & 1 == 1))  # a tie goes to the left
        b = bs if take else b
        t = min(t, ts)
        node //= 2
        if t == s.tree_t[node] and b == s.tree_b[node]:
            return  # the tree above is consistent with this node, which did not change
        s.tree_t[node], s.tree_b[node] = t, b


@_jit
def _build_tree(s):
    """The tournament tree of the predictions, bottom up (ties to the left, as :func:`_climb`)."""
    half = s.tree_t.shape[0] // 2
    for k in range(half):
        s.tree_t[half + k] = s.ev_time[k] if k < s.ev_time.shape[0] else np.inf
        s.tree_b[half + k] = k
    for node in range(half - 1, 0, -1):
        left = 2 * node + (s.tree_t[2 * node + 1] < s.tree_t[2 * node])
        s.tree_t[node], s.tree_b[node] = s.tree_t[left], s.tree_b[left]


@_jit
def _blocks(s):
    """The block minima of the state (first minimum of each block)."""
    B = s.ev_time.shape[0] // s.ev_block_min.shape[0]
    for b in range(s.ev_block_min.shape[0]):
        arg = b * B
        for q in range(b * B + 1, (b + 1) * B):
            if s.ev_time[q] < s.ev_time[arg]:
                arg = q
        s.ev_block_min[b], s.ev_block_arg[b] = s.ev_time[arg], arg


@_inline
def _moments(s, g, k, new, old):
    """Particle ``k``'s v² goes from ``old`` to ``new``: the running Σv², Σv⁴ (gas) and Σv²
    (tracers) follow, so that a sample does not sum over every particle."""
    if k < g.N:
        s.scalars[SUM_V2] += new - old
        s.scalars[SUM_V4] += new * new - old * old
    else:
        s.scalars[SUM_V2_TRACERS] += new - old


@_inline
def _collide(s, g, i, j, t):
    """Pair i–j at contact at time t: Eqs. (1.1)–(1.2), (2.2.1bis)–(2.2.2bis)."""
    C, slots, L = s.members.shape[1], s.slots, g.L
    ci, si = s.cell[i], min(s.slot[i], C - 1)
    cj, sj = s.cell[j], min(s.slot[j], C - 1)
    _, xi, yi, vxi, vyi = _motion(s, g, i, t)
    _, xj, yj, vxj, vyj = _motion(s, g, j, t)
    ti, tj = slots[ci, si, 4], slots[cj, sj, 4]
    dx, dy = _image(xj - xi, L), (yj - yi if g.walls else _image(yj - yi, L))
    norm = np.sqrt(dx * dx + dy * dy)
    norm = 1.0 if norm == 0 else norm
    sx, sy = dx / norm, dy / norm
    kind = (i >= g.N) + (j >= g.N)
    mi = g.mass_ratio if i >= g.N else 1.0
    mj = g.mass_ratio if j >= g.N else 1.0
    M, M0 = mj / (mi + mj), mi / (mi + mj)
    jn = _impulse(sx * (vxi - vxj) + sy * (vyi - vyj), g.alphas[kind], g.deltas[kind])
    wxi, wyi = vxi - M * jn * sx, vyi - M * jn * sy
    s.scalars[VIRIAL] += mi * (dx * (vxi - wxi) + dy * (vyi - wyi))  # r_ij·Δp_i
    slots[ci, si, 0], slots[ci, si, 1], slots[ci, si, 4] = xi, yi, max(t, ti)
    slots[ci, si, 2], slots[ci, si, 3] = wxi, wyi
    slots[cj, sj, 0], slots[cj, sj, 1], slots[cj, sj, 4] = xj, yj, max(t, tj)
    wxj, wyj = vxj + M0 * jn * sx, vyj + M0 * jn * sy
    slots[cj, sj, 2], slots[cj, sj, 3] = wxj, wyj
    _moments(s, g, i, wxi * wxi + wyi * wyi, vxi * vxi + vyi * vyi)
    _moments(s, g, j, wxj * wxj + wyj * wyj, vxj * vxj + vyj * vyj)
    s.count[i] += 1
    s.count[j] += 1
    s.tally[kind] += 1


@_inline
def _cross(s, g, i, axis, t):
    """Particle ``i`` crosses a wall of its cell (``axis`` 0: x, 1: y) at time t, wrapping
    around the box. Returns the move (±1), or 0 if the new cell is full."""
    C, slots, G = s.members.shape[1], s.slots, g.G
    ci, si = s.cell[i], min(s.slot[i], C - 1)
    _, xi, yi, vxi, vyi = _motion(s, g, i, t)
    ti = slots[ci, si, 4]
    cx, cy = ci % G, ci // G
    move = 1 if (vxi if axis == 0 else vyi) > 0 else -1
    new, wrap = _cell_step(cx if axis == 0 else cy, move, G if axis == 0 else g.Gy)
    cn = new + G * cy if axis == 0 else cx + G * new
    free = 0
    while free < C - 1 and s.members[cn, free] >= 0:
        free += 1
    if s.members[cn, free] >= 0:
        return 0
    wall = (new + (move < 0)) * (g.a if axis == 0 else g.ay)
    slots[cn, free, 0] = wall if axis == 0 else xi
    slots[cn, free, 1] = wall if axis == 1 else yi
    slots[cn, free, 2], slots[cn, free, 3], slots[cn, free, 4] = vxi, vyi, max(t, ti)
    s.members[ci, si] = -1
    while s.used[ci] and s.members[ci, s.used[ci] - 1] < 0:
        s.used[ci] -= 1
    s.members[cn, free] = i
    s.used[cn] = max(s.used[cn], free + 1)
    s.cell[i], s.slot[i] = cn, free
    s.image[i, axis] += wrap
    s.tally[CROSSINGS] += 1
    return move


@_inline
def _bounce(s, g, i, t):
    """Particle ``i`` hits a wall of the box at time t (between walls): elastic, v_y → −v_y,
    its row moved to t and onto the wall (y = r or H − r exactly). Its counter moves, as in a
    collision, so that the predictions of others with it go stale."""
    C, slots = s.members.shape[1], s.slots
    ci, si = s.cell[i], min(s.slot[i], C - 1)
    _, xi, yi, vxi, vyi = _motion(s, g, i, t)
    r = 0.5 * g.contact[2 if i >= g.N else 0]
    floor = yi < 0.5 * g.H
    slots[ci, si, 0], slots[ci, si, 1] = xi, r if floor else g.H - r
    slots[ci, si, 2], slots[ci, si, 3] = vxi, abs(vyi) if floor else -abs(vyi)
    slots[ci, si, 4] = max(t, slots[ci, si, 4])
    s.count[i] += 1
    s.tally[WALLS] += 1


@_inline
def _event(s, g, t_stop):
    """:func:`.jax_engine._event`: process the earliest event if it comes before ``t_stop``."""
    t, i = s.tree_t[1], s.tree_b[1]
    if not t < t_stop:
        return DONE
    s.scalars[CLOCK] = t
    if s.ev_kind[i] == WALL:
        _bounce(s, g, i, t)
        _predict(s, g, i, t, ALL)
        _climb(s, i)
        return EVENT
    if s.ev_kind[i] != 0:
        axis = s.ev_kind[i] - 1
        move = _cross(s, g, i, axis, t)
        if move == 0:
            return OVERFLOW
        # only the new cells, unless the earliest collision is not known (checked here, not in
        # _predict, whose every call it would slow)
        cells = ALL if s.col_partner[i] == UNKNOWN else NEW[2 * axis + (move > 0)]
        _predict(s, g, i, t, cells)
        _climb(s, i)
        return EVENT
    j = max(s.ev_partner[i], 0)
    if s.count[j] == s.ev_partner_count[i]:
        _collide(s, g, i, j, t)
        if s.cell[i] == s.cell[j]:
            _predict_pair(s, g, i, j, t)
        else:
            _predict(s, g, i, t, ALL)
            _predict(s, g, j, t, ALL)
        _climb(s, j)
    else:
        s.tally[STALE] += 1  # stale: the partner collided since the prediction
        _predict(s, g, i, t, ALL)
    _climb(s, i)
    return EVENT


@_jit
def _record(s, g, t, rt, means):
    """The tracers' unwrapped positions and velocities ``rt`` (N0, 4) and ⟨v²⟩ (gas), ⟨v⁴⟩ (gas),
    ⟨v²⟩ (tracers) at time t (from the running sums; between walls, in gravity, where speeds
    change between events, from those :func:`_column` has just summed afresh at t)."""
    C, N, N0, slots = s.members.shape[1], g.N, rt.shape[0], s.slots
    if g.walls:
        for p in range(N, N + N0):
            _, x, y, vx, vy = _motion(s, g, p, t)
            rt[p - N, 0], rt[p - N, 1] = x + g.L * s.image[p, 0], y
            rt[p - N, 2], rt[p - N, 3] = vx, vy
    else:
        for p in range(N, N + N0):
            c, sp = s.cell[p], min(s.slot[p], C - 1)
            for d in range(2):
                r = _drift(slots[c, sp, d], slots[c, sp, 2 + d], t - slots[c, sp, 4])
                rt[p - N, d] = r + g.L * s.image[p, d]
                rt[p - N, 2 + d] = slots[c, sp, 2 + d]
    sums = s.scalars
    means[0], means[1], means[2] = sums[SUM_V2] / N, sums[SUM_V4] / N, sums[SUM_V2_TRACERS] / N0


@_jit
def _sums(s, g, t):
    """The running sums of :func:`_moments`, summed afresh (at time t)."""
    C, slots = s.members.shape[1], s.slots
    s.scalars[SUM_V2] = s.scalars[SUM_V4] = s.scalars[SUM_V2_TRACERS] = 0.0
    for p in range(s.cell.shape[0]):
        c, sp = s.cell[p], min(s.slot[p], C - 1)
        vy = slots[c, sp, 3]
        if g.walls:
            vy = _fall_speed(vy, t - slots[c, sp, 4], g.grav)
        v2 = slots[c, sp, 2] ** 2 + vy**2
        _moments(s, g, p, v2, 0.0)


@_jit
def _profile(s, g, t, centres, width, out):
    """:func:`.kernels.profile` of the particles ``centres`` at time t into ``out``, from
    the cells within reach of the last bin only (all cells, each once, if they span the box)."""
    G, Gy, slots, bins = g.G, g.Gy, s.slots, out.shape[1]
    # a particle may stray a little out of its cell
    reach = int(np.ceil(bins * width / min(g.a, g.ay))) + 1
    span, span_y = min(2 * reach + 1, G), min(2 * reach + 1, Gy)
    for c in centres:
        cc, xc, yc, _, _ = _motion(s, g, c, t)
        x0 = cc % G - (reach if span < G else 0)
        y0 = cc // G - (reach if span_y < Gy else 0)
        for ey in range(span_y):
            for ex in range(span):
                nc = (x0 + ex) % G + G * ((y0 + ey) % Gy)
                for m in range(s.used[nc]):
                    j = s.members[nc, m]
                    if j < 0 or j >= g.N or j == c:
                        continue
                    tr, vy = t - slots[nc, m, 4], slots[nc, m, 3]
                    dx = _image(_drift(slots[nc, m, 0], slots[nc, m, 2], tr) - xc, g.L)
                    if g.walls:
                        dy = _fall(slots[nc, m, 1], vy, tr, g.grav) - yc
                        vy = _fall_speed(vy, tr, g.grav)
                    else:
                        dy = _image(_drift(slots[nc, m, 1], vy, tr) - yc, g.L)
                    k = int(np.floor(np.sqrt(dx * dx + dy * dy) / width))
                    if k < bins:
                        out[0, k] += 1.0
                        out[1, k] += slots[nc, m, 2] ** 2 + vy**2


@_jit
def _column(s, g, t, out):
    """Between walls, at time t: the histogram in y into ``out`` (5, bins: gas and tracer
    counts, their Σ v², the gas's Σ v⁴, :data:`.state.COLUMN_FIELDS`; bins of height H/bins)
    and the running sums of :func:`_moments` afresh (speeds change in flight), in one pass
    over the occupied slots in memory order."""
    slots, bins, grav = s.slots, out.shape[1], g.grav
    s.scalars[SUM_V2] = s.scalars[SUM_V4] = s.scalars[SUM_V2_TRACERS] = 0.0
    for c in range(slots.shape[0]):
        for m in range(s.used[c]):
            p = s.members[c, m]
            if p < 0:
                continue
            dt, vy = t - slots[c, m, 4], slots[c, m, 3]
            y = _fall(slots[c, m, 1], vy, dt, grav)
            vx, vy = slots[c, m, 2], _fall_speed(vy, dt, grav)
            b = min(max(int(y / g.H * bins), 0), bins - 1)
            v2 = vx * vx + vy * vy
            _moments(s, g, p, v2, 0.0)
            if p < g.N:
                out[0, b] += 1.0
                out[2, b] += v2
                out[4, b] += v2 * v2
            else:
                out[1, b] += 1.0
                out[3, b] += v2


@_jit
def _sync(s, g, t):
    """:func:`.jax_engine.sync`: every slot moved to time t, t the new zero of the clocks."""
    slots = s.slots
    for c in range(slots.shape[0]):
        for m in range(slots.shape[1]):
            dt = t - slots[c, m, 4]
            if g.walls:
                y, vy = slots[c, m, 1], slots[c, m, 3]
                slots[c, m, 0] = _drift(slots[c, m, 0], slots[c, m, 2], dt)
                slots[c, m, 1], slots[c, m, 3] = (
                    _fall(y, vy, dt, g.grav),
                    _fall_speed(vy, dt, g.grav),
                )
            else:
                for d in range(2):
                    slots[c, m, d] = _drift(slots[c, m, d], slots[c, m, 2 + d], dt)
            slots[c, m, 4] = 0.0
    for k in range(s.ev_time.shape[0]):
        s.ev_time[k] -= t
    for b in range(s.ev_block_min.shape[0]):
        s.ev_block_min[b] -= t
    s.scalars[CLOCK] -= t


@_jit
def _replica(s, g, dt_sample, max_events, rt, means, cloud, column, origins, centres, width):
    """Every sampling interval of one replica, the profiles at the samples that start a time
    origin (``origins``); ``tally`` also counts overflows and stalls."""
    for c in range(s.members.shape[0]):  # the slots of each cell up to its last member
        for m in range(s.members.shape[1]):
            if s.members[c, m] >= 0:
                s.used[c] = m + 1
    # the state's events are valid predictions (md.init and both engines keep them): a
    # particle's earliest collision is known where it is its event
    for k in range(s.cell.shape[0]):
        collides = s.ev_kind[k] == 0
        s.col_time[k] = s.ev_time[k] if collides else np.inf
        s.col_partner[k] = s.ev_partner[k] if collides else UNKNOWN
        s.col_count[k] = s.ev_partner_count[k]
    _build_tree(s)
    _sums(s, g, s.scalars[CLOCK])
    for k in range(rt.shape[0]):
        t_stop = (k + 1) * dt_sample
        for _ in range(max_events):
            status = DONE if s.tally[OVERFLOWS] else _event(s, g, t_stop)
            if status == DONE:
                break
            s.tally[OVERFLOWS] += status == OVERFLOW
        if s.tree_t[1] < t_stop and not s.tally[OVERFLOWS]:
            s.tally[STALLS] += 1  # stall: max_events reached
        if g.walls:
            _column(s, g, t_stop, column[k])
        _record(s, g, t_stop, rt[k], means[k])
        if origins[k]:
            _profile(s, g, t_stop, centres[0], width, cloud[k, 0])
            _profile(s, g, t_stop, centres[1], width, cloud[k, 1])
    _blocks(s)
    _sync(s, g, rt.shape[0] * dt_sample)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _replicas(a, N, G, box, cell, Gy, height, cell_y, nbr, contact, alphas, deltas, mass_ratio,
              walls, gravity, dt_sample, max_events, rt, means, cloud, column, origins, centres,
              width):  # fmt: skip
    """:func:`_replica` for each replica of the batch ``a`` (a :class:`Replica` of arrays with a
    leading replica axis), in parallel threads."""
    for r in numba.prange(a.slots.shape[0]):
        g = Geometry(N, G, box[r], cell[r], Gy, height[r], cell_y[r], nbr, contact[r], alphas[r],
                     deltas[r], mass_ratio[r], walls, gravity[r])  # fmt: skip
        _replica(_row(a, r), g, dt_sample[r], max_events, rt[r], means[r], cloud[r], column[r],
                 origins[r], centres, width)  # fmt: skip


def _run(s, config, n_samples):
    """Run ``n_samples`` sampling intervals of the flat batch of states ``s`` (NumPy arrays with
    one leading replica axis), updating its particle and event arrays in place and synchronising
    their clocks. Returns the new tallies (``tally``, ``health`` fields, ``clock``) and the
    records: rt (R, n_samples, N0, 4: positions, velocities), means (R, n_samples, 3), the
    profiles (R, n_samples, 2, 2, cloud_bins; zero between time origins), the histograms in y
    (R, n_samples, 5, column_bins; between walls, else None)."""
    R, m, P = s.clock.shape[0], s.model, s.particles.cell.shape[1]
    dtype = s.particles.slots.dtype
    tree = 2 ** int(np.ceil(np.log2(s.events.time.shape[1])))
    counts = [getattr(s.tally, f) for f in _TALLY] + [getattr(s.health, f) for f in _HEALTH]
    tally = np.stack(counts, axis=-1).astype(np.int64)
    state = {"virial": s.tally.virial, "clock": s.clock}
    scalars = np.stack([state.get(f, np.zeros_like(s.clock)) for f in _SCALARS], axis=-1)
    work = Replica(
        **{f: numba_views.field(s, path) for f, path in VIEWS.items()},
        used=np.zeros(s.particles.members.shape[:2], np.int64),
        tree_t=np.empty((R, 2 * tree), dtype),
        tree_b=np.zeros((R, 2 * tree), np.int64),
        col_time=np.empty((R, P), dtype),
        col_partner=np.empty((R, P), np.int64),
        col_count=np.zeros((R, P), s.particles.count.dtype),
        tally=tally,
        scalars=scalars,
    )
    rt = np.zeros((R, n_samples, config.tracers, 4), dtype)
    means = np.zeros((R, n_samples, 3), dtype)
    cloud = np.zeros((R, n_samples, 2, 2, config.cloud_bins), dtype)
    column = np.zeros((R, n_samples, 5, config.column_bins), dtype)
    origins = config.is_origin(s.tick.astype(np.int64)[:, None] + np.arange(n_samples))
    _replicas(work, config.particles, config.grid, m.box, m.cell, config.grid_y, m.height,
              m.cell_y, neighbours(config.grid, config.grid_y), m.contact, m.alpha_pair,
              m.delta_pair, m.mass_ratio, config.walls, m.gravity, m.dt_sample,
              config.max_events, rt, means, cloud, column, origins, cloud_centres(config),
              config.cloud_width)  # fmt: skip
    out = {f: tally[:, i].astype(np.int32) for i, f in enumerate(_TALLY + _HEALTH)}
    return out, scalars, rt, means, cloud, column if config.walls else None


def advance(s: State, config: Config, n_samples: int, out=None, host=False) -> State:
    """``n_samples`` sampling intervals of a concrete state with any leading batch axes (never
    modified), then the same :func:`.kernels.record` of the samples as the JAX engine. The
    particle and event arrays are copied into ``out`` (a state of flat host arrays, e.g. one no
    longer needed) if given, else into new arrays; ``host``: return them as those NumPy arrays
    (no copy back into JAX arrays)."""
    batch = s.clock.shape
    flat = flatten_batch(s, batch, np.asarray)
    heavy = (flat.particles, flat.events)
    work = out if out is not None else jax.tree_util.tree_map(np.empty_like, heavy)
    jax.tree_util.tree_map(np.copyto, work, heavy)
    flat = dataclasses.replace(flat, particles=work[0], events=work[1])
    counts, scalars, rt, means, cloud, column = _run(flat, config, n_samples)
    tally = dataclasses.replace(flat.tally, **{f: counts[f] for f in _TALLY},
                                virial=scalars[:, VIRIAL])  # fmt: skip
    health = dataclasses.replace(flat.health, **{f: counts[f] for f in _HEALTH})
    light = dataclasses.replace(flat, tally=tally, health=health, clock=scalars[:, CLOCK])
    light = _records(dataclasses.replace(light, particles=None, events=None), rt, means, cloud,
                     column, config)  # fmt: skip
    keep = (lambda x: x) if host else jnp.asarray
    flat = dataclasses.replace(light, particles=jax.tree_util.tree_map(keep, work[0]),
                               events=jax.tree_util.tree_map(keep, work[1]))  # fmt: skip
    return unflatten_batch(flat, batch)


def chunked(config: Config):
    """``advance(s, n)`` for the driver: each chunk writes into the host arrays of the chunk
    before last (two sets in turn), so no chunk allocates (fresh pages cost more than the copy)
    and the state that a Ctrl-C leaves to the checkpoint stays whole."""
    spare = []

    def advance_chunk(s, n):
        new = advance(s, config, n, out=spare.pop() if spare else None, host=True)
        if isinstance(s.particles.slots, np.ndarray):  # the host arrays of the chunk before
            spare.append(flatten_batch((s.particles, s.events), s.clock.shape, np.asarray))
        return new

    return advance_chunk


@functools.partial(jax.jit, static_argnums=5)
def _records(light: State, rt, means, cloud, column, config: Config) -> State:
    """:func:`.kernels.record` the samples (R, n, …) in order into ``light`` (a state
    without particles: they are already synchronised, only the observed time moves on)."""

    if rt.shape[1] == 0:
        return light

    def one(x, rt, means, cloud, column):
        def sample(k, y):
            col = None if column is None else column[k]
            return record(y, config, rt[k], means[k], cloud[k], col)

        x = jax.lax.fori_loop(0, rt.shape[0], sample, x)
        return dataclasses.replace(x, time=x.time + rt.shape[0] * x.model.dt_sample)

    return jax.vmap(one)(light, rt, means, cloud, column)
