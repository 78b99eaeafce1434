"""One event of the MD's numba engine (:mod:`.numba_engine`) on one replica's arrays: the
replica's layout (:class:`Replica`, :class:`Geometry`, the named columns of its counts and
floats), the free flight and box of :mod:`.geometry` compiled for scalars, and the pieces of
an event: ``_event`` is :mod:`.jax_engine`'s ``next_event``, ``_collide`` is ``collision`` with
its writes, ``_cross`` is ``crossing`` with its writes, ``_predict`` and ``_climb`` are
``predict`` and ``_repredict``; ``_bounce`` is the hit of a wall (between walls only)."""

import functools
from collections import namedtuple

import numba
import numpy as np

from ...collisions import impulse
from .. import numba_views
from . import geometry
from .state import Health, State, Tally

# No reference counting (``_nrt=False``; these functions allocate nothing): numba increfs and
# decrefs each array it takes out of a state tuple with an out-of-line call, in pairs that its
# pruning leaves in branchy loops, and those calls cost more than the event's arithmetic.
_jit = functools.partial(numba.njit, cache=True, error_model="numpy", _nrt=False)
_inline = _jit(inline=numba_views.INLINE)  # by numba (by default): an event is one loop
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
