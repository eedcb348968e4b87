"""Compiled inner loops of the reception side (numba, ``cache=True``; the model is in
:mod:`~sgcp_des.radio.reassembly`): one broadcast TB's (TB, receiver) pairs applied to its
message's row of the per-radio reception pool in a single pass, a final message's rows
gathered into the message-row buffer (its pool row reset for reuse) in another, and the
per-row columns of buffered messages (:func:`message_columns`, for
:class:`~sgcp_des.radio.message_rows.MessageRows`) in a third, instead of chains of small
numpy calls per TB, per message and per column."""

from __future__ import annotations

import numpy as np
from numba import njit

from .types import read_only


@njit(cache=True)
def broadcast_tb(t_del, got, seg, fail, track_fail, rx, ok, cause, t_end, new_out):
    """Apply the pairs ``(rx[j], ok[j], cause[j])`` of one broadcast TB (segment ``seg``)
    ended at ``t_end`` (us) to its message, and return ``k``: ``new_out[:k]`` are the radios
    that completed the packet with this TB, in pair order.

    ``t_del`` / ``fail`` are the message's per-radio delivery times (us, NaN: none yet) and
    last loss causes (index in CAUSES, -1: none), e.g. its row of the reception pool. A pair
    received marks the segment at the radio (``got[seg, r]``, when ``got`` has rows: a
    multi-segment packet) and, when the radio has no delivery time yet (``t_del[r]`` NaN)
    and now holds every segment, sets ``t_del[r] = t_end``. A pair lost records its cause in
    ``fail[r]`` (the last failure of a radio wins) when ``track_fail``."""
    multi = got.shape[0] > 0
    k = 0
    for j in range(rx.size):
        r = rx[j]
        if ok[j]:
            if multi:
                got[seg, r] = True
            if np.isnan(t_del[r]):
                complete = True
                if multi:
                    for s in range(got.shape[0]):
                        if not got[s, r]:
                            complete = False
                            break
                if complete:
                    t_del[r] = t_end
                    new_out[k] = r
                    k += 1
        elif track_fail:
            fail[r] = cause[j]
    return k


@njit(cache=True)
def take_rows(t_del, fail, dests, node_of, out_dst, out_t, out_fail, pos):
    """Append the rows of a final broadcast message to the row buffer at ``pos`` and reset
    its reception state; returns how many rows.

    ``dests[r]``: radio ``r`` is a traced destination (ascending radio index gives the row
    order); a row holds the node id ``node_of[r]``, the delivery time ``t_del[r]`` (us,
    NaN) and the last loss cause ``fail[r]``. Afterwards every ``t_del`` is NaN, every
    ``fail`` -1 and every ``dests`` False (the pool row can serve the next message)."""
    k = pos
    for r in range(dests.size):
        if dests[r]:
            out_dst[k] = node_of[r]
            out_t[k] = t_del[r]
            out_fail[k] = fail[r]
            k += 1
    reset_row(t_del, fail, dests)
    return k - pos


@njit(cache=True, inline="always")
def reset_row(t_del, fail, dests):
    """A pool row's reception state as a fresh message needs it: every delivery time NaN,
    every loss cause -1, no traced destination."""
    for r in range(t_del.size):
        t_del[r] = np.nan
        fail[r] = -1
        dests[r] = False


@njit(cache=True)
def copy_dests(d_pool, dests, todo, k):
    """The traced destinations of pool rows waiting for them: for ``q < k`` the first
    ``dests.shape[1]`` entries of row ``todo[0, q]`` of ``d_pool`` take row ``todo[1, q]`` (the
    source radio) of the destination matrix ``dests``, in that order."""
    w = dests.shape[1]
    for q in range(k):
        row = d_pool[todo[0, q]]
        src = dests[todo[1, q]]
        for c in range(w):
            row[c] = src[c]


@njit(cache=True)
def message_columns(per_msg, counts, t, fail, radio_drop, delivered, lut, type_codes, codes,
                    late):
    """The per-row columns of buffered messages in one pass (instead of a
    ``np.repeat`` per group of columns and a chain of ``where`` and gathers): message ``m``
    has the next ``counts[m]`` rows, in order. ``per_msg[:, m]``: (deadline_us, MAC drop
    reason as an index into DROP_CAUSES (-1: none), msg_type code) (3, M); row ``j`` gets
    ``type_codes[j]`` the type code (when ``type_codes`` is not empty), ``codes[j]`` the
    drop cause code ``lut[...]`` of :func:`~sgcp_des.radio.message_rows.drop_cause_index`
    (``delivered`` when ``t[j]`` (us) is finite, else the reason, else ``radio_drop`` of the
    radio cause ``fail[j]``, -1: its last entry) and ``late[j]``: ``t[j]`` finite and after
    the deadline (compared as float64)."""
    j = 0
    with_types = type_codes.size > 0
    n_rd = radio_drop.size
    for m in range(counts.size):
        deadline = per_msg[0, m]
        reason = per_msg[1, m]
        for _ in range(counts[m]):
            if with_types:
                type_codes[j] = per_msg[2, m]
            tj = t[j]
            if np.isfinite(tj):
                codes[j] = lut[delivered]
                late[j] = tj > np.float64(deadline)
            else:
                if reason >= 0:
                    codes[j] = lut[reason]
                else:
                    f = np.int64(fail[j])
                    codes[j] = lut[radio_drop[f + n_rd if f < 0 else f]]
                late[j] = False
            j += 1


#: flags of a TB in :func:`block_broadcasts`: its message is traced / final after it
TRACED, FINAL = 1, 2


@njit(cache=True)
def block_broadcasts(slots, slot_us, tb0, bounds, pair_tb, rx, ok, cause, per_tb, t_pool,
                     f_pool, d_pool, node_of, out_dst, out_t, out_fail, pos, dests, todo, n_todo):
    """Every slot of a block whose TBs are all single-segment broadcasts, in one call,
    slot by slot in slot order: slot ``b`` (``slots[b]``, ending at ``(slots[b] + 1)
    slot_us`` us) holds the TBs ``tb0[b] .. tb0[b+1]-1`` and the pairs
    ``bounds[b] .. bounds[b+1]-1`` (``pair_tb[j]``:
    the pair's TB in the block); its pairs are applied, then the rows of its final messages
    appended. ``per_tb[0, i]``: the pool row of TB ``i``'s message (-1: a TB to ignore);
    ``per_tb[1, i]``: its flags (TRACED, FINAL: final after the TB; only traced messages
    have destinations, so only they get rows, by :func:`take_rows`); ``per_tb[2, i]`` gets
    the rows appended for it. A pair received sets the radio's delivery time if it has none;
    a pair lost of a traced message records its cause. Returns the rows appended. First the
    pool rows waiting for their traced destinations get them (:func:`copy_dests` of
    ``dests``, ``todo``, ``n_todo``).

    An untraced message's pool row holds no loss causes and no destinations (no path writes
    them), so when it is final its row is only reset (no rows): the pairs of its final TB
    are skipped, since nothing reads the delivery times they would set before that reset
    (every message of a summary run, and a traced run's warm-up messages)."""
    copy_dests(d_pool, dests, todo, n_todo)
    rows = per_tb[0]
    flags = per_tb[1]
    k = pos
    for b in range(slots.size):
        t_end = float((slots[b] + 1) * slot_us)
        j, end = bounds[b], bounds[b + 1]
        while j < end:
            i = pair_tb[j]
            row = rows[i]
            if row < 0 or (flags[i] & (TRACED | FINAL)) == FINAL:
                # the TB's run of pairs at once (pairs of a slot's own outcome may be out of
                # TB order: a later run of the TB's is skipped when it comes)
                j += 1
                while j < end and pair_tb[j] == i:
                    j += 1
                continue
            r = rx[j]
            if ok[j]:
                if np.isnan(t_pool[row, r]):
                    t_pool[row, r] = t_end
            elif flags[i] & TRACED:
                f_pool[row, r] = cause[j]
            j += 1
        for i in range(tb0[b], tb0[b + 1]):
            per_tb[2, i] = 0
            row = rows[i]
            if not flags[i] & FINAL or row < 0:
                continue
            if flags[i] & TRACED:
                c = take_rows(t_pool[row], f_pool[row], d_pool[row], node_of, out_dst, out_t,
                              out_fail, k)
                per_tb[2, i] = c
                k += c
            else:  # no destinations, so no rows: only the reset take_rows ends with
                reset_row(t_pool[row], f_pool[row], d_pool[row])
    return k - pos


def warm_up() -> None:
    """Load (or compile) the kernels for the MAC's argument types: the medium's pair arrays
    are read-only (a slot's own slices), reordered copies of them writable."""
    t_pool = np.full((1, 1), np.nan)
    f_pool = np.full((1, 1), -1, dtype=np.int16)
    d_pool = np.ones((1, 1), dtype=bool)
    one = np.zeros(1, dtype=np.int64)
    out_d, out_t, out_f = np.zeros(1, dtype=np.int64), np.zeros(1), np.zeros(1, dtype=np.int16)
    for frozen in (False, True):
        rx, ok, cause = (np.zeros(1, dtype=np.int64), np.ones(1, dtype=bool),
                         np.zeros(1, dtype=np.int8))
        if frozen:
            rx, ok, cause = read_only(rx), read_only(ok), read_only(cause)
        for g in (np.zeros((2, 1), dtype=bool), np.zeros((0, 0), dtype=bool)):
            broadcast_tb(t_pool[0], g, 0, f_pool[0], True, rx, ok, cause, 1.0,
                         np.zeros(1, dtype=np.int64))
    take_rows(t_pool[0], f_pool[0], d_pool[0], one, out_d, out_t, out_f, 0)
    two = np.array([0, 1], dtype=np.int64)
    dests, todo = np.zeros((1, 1), dtype=np.bool_), np.zeros((2, 1), dtype=np.int64)
    block_broadcasts(one, 1, two, two, read_only(np.zeros(1, dtype=np.int64)), rx, ok, cause,
                     np.zeros((3, 1), dtype=np.int64), t_pool, f_pool, d_pool, one, out_d, out_t,
                     out_f, 0, dests, todo, 1)
    copy_dests(d_pool, dests, todo, 1)
    # one message of one row, delivered at t=0.0: the body runs, every index in range
    i16 = np.zeros(1, dtype=np.int16)
    message_columns(np.zeros((3, 1), dtype=np.int64), np.ones(1, dtype=np.int64), np.zeros(1),
                    i16, one, 0, i16.copy(), i16.copy(), i16.copy(), np.zeros(1, dtype=np.bool_))
