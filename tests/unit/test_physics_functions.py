"""The named slot-physics functions (radio/physics.py) against brute-force loops written from
the equations, on small random cases (hypothesis)."""

from __future__ import annotations

import math
import sys

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.radio import link_kernels, physics
from sgcp_des.radio.types import CAUSES

mw = st.floats(1e-15, 1e-3, allow_nan=False)
unit = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(fade=st.floats(0.0, 20.0), p=mw, g=st.floats(1e-14, 1e-5), e=unit)
def test_received_power_is_the_product(fade, p, g, e) -> None:
    assert physics.received_power_mw(fade, p, g, e) == fade * (p * g) * e


@settings(max_examples=60, deadline=None)
@given(xs=st.lists(mw, min_size=1, max_size=12))
def test_slot_power_sums_every_tb(xs) -> None:
    x = np.array(xs)
    got = physics.slot_power_mw(x, x.size)
    assert math.isclose(got, math.fsum(xs), rel_tol=1e-12)
    # the order the medium's S-RSSI and interference rely on: x_0 + (x_1 + ... + x_{n-1})
    rest = 0.0
    for v in xs[1:]:
        rest += v
    assert got == (xs[0] + rest if len(xs) > 1 else xs[0])


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_sinr_per_subchannel_against_a_loop_over_interferers(data) -> None:
    """SINR of TB i on subchannel k: its power over the others' plus the noise, from the slot
    total the kernel passes in (the clamp only absorbs the rounding of the difference)."""
    powers = data.draw(st.lists(mw, min_size=1, max_size=6))
    i = data.draw(st.integers(0, len(powers) - 1))
    noise = data.draw(st.floats(1e-13, 1e-10))
    total = physics.slot_power_mw(np.array(powers), len(powers))
    den = math.fsum(p for j, p in enumerate(powers) if j != i) + noise
    want = powers[i] / den
    got = physics.sinr_subchannel(powers[i], total, noise)
    # the summed total carries up to ~n eps of itself; subtracting the TB's own power leaves
    # that error on a denominator that may be far smaller (a weak interferer beside it)
    tol = 1e-12 + 8 * sys.float_info.epsilon * total / den
    assert math.isclose(got, want, rel_tol=tol)


@settings(max_examples=60, deadline=None)
@given(sinrs=st.lists(st.floats(1e-4, 1e4), min_size=1, max_size=10),
       beta=st.floats(0.5, 50.0), eesm=st.booleans())
def test_effective_sinr_against_the_mapping(sinrs, beta, eesm) -> None:
    terms = 0.0
    for x in sinrs:
        terms += physics.esm_term(x, beta, eesm)
    got = physics.effective_sinr_lin(terms, len(sinrs), beta, eesm)
    if eesm:
        acc = math.fsum(math.exp(-x / beta) for x in sinrs) / len(sinrs)
        want = -beta * math.log(acc) if acc > 0 else math.inf
        assert min(sinrs) * (1 - 1e-9) <= got <= max(sinrs) * (1 + 1e-9) or acc == 0
    else:
        want = math.fsum(sinrs) / len(sinrs)
    assert got == want or math.isclose(got, want, rel_tol=1e-9)


flags = st.booleans()


@settings(max_examples=200, deadline=None)
@given(hd=flags, in_range=flags, sci=flags, dec=flags, sci0=flags, dec0=flags)
def test_loss_cause_is_the_counterfactual_chain(hd, in_range, sci, dec, sci0, dec0) -> None:
    """Each cause by its own definition (what would have happened without the slot's other
    transmissions), checked as properties rather than re-running the chain."""
    c = CAUSES[physics.loss_cause(hd, in_range, sci, dec, sci0, dec0)]
    assert (c == "half_duplex") == hd
    assert (c == "out_of_range") == (not hd and not in_range)
    assert (c == "ok") == (not hd and in_range and sci and dec)
    if c == "propagation":  # lost even with no other transmission
        assert not (sci0 and dec0) and not (sci and dec)
    if c == "collision":  # decodes alone, the PSSCH fails with the others
        assert sci0 and dec0 and not dec
    if c == "sci":  # decodes alone, PSSCH survives the interference, the PSCCH does not
        assert sci0 and dec0 and dec and not sci


@settings(max_examples=40, deadline=None)
@given(s=st.lists(mw, min_size=1, max_size=8), re=st.integers(12, 600))
def test_pssch_rsrp_is_the_mean_power_per_resource_element(s, re) -> None:
    total = 0.0
    for v in s:
        total += v
    assert physics.pssch_rsrp_mw(total, len(s) * re) == total / (len(s) * re)


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_link_estimates_against_a_per_sample_loop(data) -> None:
    """Last SINR and EWMA of the interference plus noise per link, samples in order,
    half-duplex samples skipped (the kernel applies them in one pass)."""
    cap = 4
    n = data.draw(st.integers(1, 12))
    tbs = data.draw(st.lists(st.integers(0, 2), min_size=n, max_size=n))
    cols = np.array([0, 1, 3], dtype=np.int64)
    pair_col = data.draw(st.lists(st.integers(0, 2), min_size=n, max_size=n))
    tx = np.array([3, 0, 1], dtype=np.int64)
    sinr = np.array(data.draw(st.lists(st.floats(-20, 40), min_size=n, max_size=n)))
    inn = np.array(data.draw(st.lists(mw, min_size=n, max_size=n)))
    cause = np.array(data.draw(st.lists(st.integers(0, len(CAUSES) - 1), min_size=n,
                                        max_size=n)), dtype=np.int8)
    w = data.draw(st.floats(0.01, 1.0))
    hd = CAUSES.index("half_duplex")
    last = np.full(cap * cap, np.nan)
    ewma = np.full(cap * cap, np.nan)
    link_kernels.update_links(np.array(tbs, dtype=np.int64), np.array(pair_col, dtype=np.int64),
                              tx, cols, sinr, inn, cause, hd, cap, last, ewma, w)
    want_last: dict[int, float] = {}
    want_ewma: dict[int, float] = {}
    for q in range(n):
        if cause[q] == hd:
            continue
        li = int(tx[tbs[q]]) * cap + int(cols[pair_col[q]])
        want_last[li] = float(sinr[q])
        cur = want_ewma.get(li)
        want_ewma[li] = float(inn[q]) if cur is None else w * float(inn[q]) + (1 - w) * cur
    for li in range(cap * cap):
        if li in want_last:
            assert last[li] == want_last[li] and ewma[li] == want_ewma[li]
        else:
            assert np.isnan(last[li]) and np.isnan(ewma[li])
