"""Compiled terms of Alg. 1's candidate evaluation (numba, ``cache=True``) for the exponential
utility ``f(rho) = f_max (1 - exp(-rho / rho0))`` of :class:`~sgcp_des.perception.utility.
Utility`.

A triggered CAV evaluates, for its own coalition and every neighbouring one, V_i^early and
the values V(S), V(S + i): a dozen numpy calls on small arrays each, where the call chain,
not the arithmetic, is the cost. :func:`join_terms` computes them for all the coalitions of
one decision in one call with the arithmetic of :func:`~sgcp_des.protocol.coalition.
_v_early` and :meth:`~sgcp_des.protocol.coalition._Game.value` in the same order, so the
results equal the numpy ones to the bit:

* f per element as numpy's ``f_max * -expm1(-maximum(rho, 0) / rho0)`` (the same libm
  ``expm1``; on CPUs with AVX512-SKX numpy takes Intel SVML's ``expm1``, whose last bits
  may differ: there the two paths agree only to rounding);
* a sum over vehicles (``a.sum(axis=0)`` of a (k, n) array) adds the rows in order when
  ``a`` is C-ordered (``rho[members]``, in V(S)), except for a single column, which numpy
  reduces pairwise; the masked columns ``rho[s][:, mask]`` of V_i^early come out F-ordered,
  and numpy reduces each of them pairwise (:func:`_column_sum`; the two differ in the last
  bits from 8 vehicles on);
* a sum over cells is numpy's pairwise summation of a contiguous row (:func:`pairwise_sum`:
  eight running partial sums per block of at most 128, halves above).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _block_sum(a, lo, n):
    """numpy's pairwise sum of ``a[lo:lo + n]`` for ``n <= 128`` (one block): a plain loop
    below 8, else eight running partial sums combined as a tree, then the rest."""
    if n < 8:
        res = 0.0
        for k in range(n):
            res += a[lo + k]
        return res
    r0 = a[lo]
    r1 = a[lo + 1]
    r2 = a[lo + 2]
    r3 = a[lo + 3]
    r4 = a[lo + 4]
    r5 = a[lo + 5]
    r6 = a[lo + 6]
    r7 = a[lo + 7]
    k = 8
    m = n - n % 8
    while k < m:
        r0 += a[lo + k]
        r1 += a[lo + k + 1]
        r2 += a[lo + k + 2]
        r3 += a[lo + k + 3]
        r4 += a[lo + k + 4]
        r5 += a[lo + k + 5]
        r6 += a[lo + k + 6]
        r7 += a[lo + k + 7]
        k += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while k < n:
        res += a[lo + k]
        k += 1
    return res


@njit(cache=True)
def pairwise_sum(a, lo, n):
    """``np.sum(a[lo:lo + n])`` of a float64 array to the bit (numpy's pairwise summation:
    blocks of at most 128, :func:`_block_sum`; above, the halves ``n2 = n / 2`` rounded down
    to a multiple of 8 and ``n - n2``, summed as ``left + right``). The recursion runs on an
    explicit stack: a cached kernel calling a recursive one fails to load its symbol."""
    if n <= 128:
        return _block_sum(a, lo, n)
    depth = 128  # halving from n < 2^63 to 128 takes fewer levels
    los = np.empty(depth, dtype=np.int64)
    ns = np.empty(depth, dtype=np.int64)
    stage = np.zeros(depth, dtype=np.int64)
    vals = np.empty(depth)
    top = 0
    los[0] = lo
    ns[0] = n
    nv = 0
    while top >= 0:
        lo_t = los[top]
        n_t = ns[top]
        if n_t <= 128:
            vals[nv] = _block_sum(a, lo_t, n_t)
            nv += 1
            top -= 1
            continue
        n2 = n_t // 2
        n2 -= n2 % 8
        if stage[top] == 0:  # the left half first
            stage[top] = 1
            top += 1
            los[top] = lo_t
            ns[top] = n2
            stage[top] = 0
        elif stage[top] == 1:  # then the right half
            stage[top] = 2
            top += 1
            los[top] = lo_t + n2
            ns[top] = n_t - n2
            stage[top] = 0
        else:  # both done: left + right
            right = vals[nv - 1]
            vals[nv - 2] = vals[nv - 2] + right
            nv -= 1
            top -= 1
    return vals[0]


@njit(cache=True)
def _f(r, f_max, rho0):
    """f(rho) of one density, as :meth:`Utility.f` computes it per element (f(0) = 0 exactly,
    without the exp: most cells of a coalition's universe hold no point of a member)."""
    if r == 0.0:
        return 0.0
    return f_max * -math.expm1(-max(r, 0.0) / rho0)


@njit(cache=True)
def _column_sum(rho, rows, g, scratch):
    """``rho[rows][:, [g]].sum(axis=0)[0]`` (one column: numpy reduces it pairwise)."""
    for k in range(rows.shape[0]):
        scratch[k] = rho[rows[k], g]
    return pairwise_sum(scratch, 0, rows.shape[0])


@njit(cache=True)
def _v_early(i, s, rho, req, sens, f_max, rho0, cols, base, terms, scratch):
    """V_i^early(S) over ``s`` (sorted unique, without i): coalition._v_early."""
    if s.shape[0] == 0:
        return 0.0
    n_cells = rho.shape[1]
    m = 0
    for g in range(n_cells):
        if not sens[i, g]:
            continue
        hit = False
        for k in range(s.shape[0]):
            if req[s[k], g]:
                hit = True
                break
        if hit:
            cols[m] = g  # the masked cells G_i^sens cap G_S^req, in order
            m += 1
    if m == 0:
        return 0.0
    for q in range(m):
        # rho[s][:, mask] is laid out vehicle axis fastest (F order), so numpy reduces every
        # column pairwise (differs from adding the rows in order from 8 vehicles on)
        base[q] = _column_sum(rho, s, cols[q], scratch)
    for q in range(m):
        g = cols[q]
        r = rho[i, g]
        # f(b + 0) - f(b) is exactly 0
        terms[q] = 0.0 if r == 0.0 else _f(base[q] + r, f_max, rho0) - _f(base[q], f_max, rho0)
    return pairwise_sum(terms, 0, m)


@njit(cache=True)
def _value(m_idx, rho, f_max, rho0, terms, scratch):
    """V(S) of ``m_idx`` (sorted unique): coalition._Game.value, with f(rho_i,g) as numpy's f
    of the rows gives it (elementwise)."""
    k_n = m_idx.shape[0]
    if k_n == 0:
        return 0.0
    n_cells = rho.shape[1]
    for g in range(n_cells):
        if n_cells == 1:
            tot = _column_sum(rho, m_idx, g, scratch)
        else:
            tot = rho[m_idx[0], g]
            for k in range(1, k_n):
                tot += rho[m_idx[k], g]
        if tot == 0.0:  # no member has a point here (densities >= 0): f(0) - max f(0) = 0
            terms[g] = 0.0
            continue
        best = _f(rho[m_idx[0], g], f_max, rho0)
        for k in range(1, k_n):
            fk = _f(rho[m_idx[k], g], f_max, rho0)
            if fk > best:
                best = fk
        terms[g] = _f(tot, f_max, rho0) - best
    return pairwise_sum(terms, 0, n_cells)


@njit(cache=True)
def _with(s, i):
    """``s`` (sorted unique, without i) with ``i`` inserted in order."""
    out = np.empty(s.shape[0] + 1, dtype=np.int64)
    k = 0
    placed = False
    for q in range(s.shape[0]):
        if not placed and i < s[q]:
            out[k] = i
            k += 1
            placed = True
        out[k] = s[q]
        k += 1
    if not placed:
        out[k] = i
    return out


@njit(cache=True)
def join_terms(i, flat, bounds, rho, req, sens, f_max, rho0):
    """For each coalition ``S_c = flat[bounds[c]:bounds[c + 1]]`` (sorted unique local
    indices, i not among them): ``(V_i^early(S_c), V(S_c), V(S_c + i))`` as three (C,)
    arrays, utility units."""
    n_c = bounds.shape[0] - 1
    ve = np.zeros(n_c)
    v_s = np.zeros(n_c)
    v_si = np.zeros(n_c)
    n_cells = rho.shape[1]
    cols = np.empty(max(n_cells, 1), dtype=np.int64)
    base = np.empty(max(n_cells, 1))
    terms = np.empty(max(n_cells, 1))
    scratch = np.empty(flat.shape[0] + 1)
    for c in range(n_c):
        s = flat[bounds[c]:bounds[c + 1]]
        ve[c] = _v_early(i, s, rho, req, sens, f_max, rho0, cols, base, terms, scratch)
        v_s[c] = _value(s, rho, f_max, rho0, terms, scratch)
        v_si[c] = _value(_with(s, i), rho, f_max, rho0, terms, scratch)
    return ve, v_s, v_si


@njit(cache=True)
def beta_counts(pred, cells, req, s):
    """``(|G_i^pred|, |G_i^pred cap G_S^req|)`` of the predicted cells ``pred`` (any order,
    repeats counted once), the strictly increasing universe ``cells`` and the members ``s``
    whose requirement masks ``req`` make G_S^req: coalition._beta's counts."""
    p = np.sort(pred)
    n_pred = 0
    n_in = 0
    n_cells = cells.shape[0]
    for q in range(p.shape[0]):
        if q > 0 and p[q] == p[q - 1]:
            continue
        n_pred += 1
        pos = np.searchsorted(cells, p[q])
        if pos < n_cells and cells[pos] == p[q]:
            for k in range(s.shape[0]):
                if req[s[k], pos]:
                    n_in += 1
                    break
    return n_pred, n_in
