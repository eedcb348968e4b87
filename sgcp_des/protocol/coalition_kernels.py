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
  ``expm1``);
* a sum over vehicles (``a.sum(axis=0)`` of a (k, n) array) adds the rows in order, except
  for a single column, which numpy reduces pairwise (:func:`_column_sum`);
* a sum over cells is numpy's pairwise summation of a contiguous row (:func:`pairwise_sum`:
  eight running partial sums per block of at most 128, halves above).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def pairwise_sum(a, lo, n):
    """``np.sum(a[lo:lo + n])`` of a float64 array to the bit (numpy's pairwise summation)."""
    if n < 8:
        res = 0.0
        for k in range(n):
            res += a[lo + k]
        return res
    if n <= 128:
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
    n2 = n // 2
    n2 -= n2 % 8
    return pairwise_sum(a, lo, n2) + pairwise_sum(a, lo + n2, n - n2)


@njit(cache=True)
def _f(r, f_max, rho0):
    """f(rho) of one density, as :meth:`Utility.f` computes it per element."""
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
        g = cols[q]
        if m == 1:
            b = _column_sum(rho, s, g, scratch)
        else:
            b = rho[s[0], g]
            for k in range(1, s.shape[0]):
                b += rho[s[k], g]
        base[q] = b
    for q in range(m):
        g = cols[q]
        terms[q] = _f(base[q] + rho[i, g], f_max, rho0) - _f(base[q], f_max, rho0)
    return pairwise_sum(terms, 0, m)


@njit(cache=True)
def _value(m_idx, rho, f_rho, f_max, rho0, terms, scratch):
    """V(S) of ``m_idx`` (sorted unique): coalition._Game.value."""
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
        best = f_rho[m_idx[0], g]
        for k in range(1, k_n):
            if f_rho[m_idx[k], g] > best:
                best = f_rho[m_idx[k], g]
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
def join_terms(i, flat, bounds, rho, f_rho, req, sens, f_max, rho0):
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
        v_s[c] = _value(s, rho, f_rho, f_max, rho0, terms, scratch)
        v_si[c] = _value(_with(s, i), rho, f_rho, f_max, rho0, terms, scratch)
    return ve, v_s, v_si
