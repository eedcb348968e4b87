"""Where the mean-gain refresh starts to pay on several threads, on this machine.

``python -m analysis.thread_bench [--radios 20,50,100,200,400,1000] [--reps 15]`` times the
compiled refresh (:func:`sgcp_des.radio.gain_kernels.refresh_moved_pairs`, every pair of
``n`` radios on a 2 km ring moved, shadowing evolved) on one thread and on all of numba's
(``NUMBA_NUM_THREADS``), alternated call by call, and prints the median of each in us and
their ratio per radio count. The refresh switches to the threads from
:data:`~sgcp_des.radio.gain_kernels.PARALLEL_MIN_PAIRS` pairs; the README's section
Performance gives the figures its value rests on. Run it on an idle machine: the other
threads' wait measures the neighbours' load. Nothing here is asserted in the tests.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

from sgcp_des.radio.gain_kernels import refresh_moved_pairs
from sgcp_des.radio.physics import thread_count

RING_M = 2000.0  # the highway bench's ring (m)


def time_refresh(n: int, threads: Sequence[int], reps: int,
                 seed: int = 1) -> dict[int, float]:
    """Median seconds of one refresh of ``n`` radios per thread count in ``threads`` (calls
    alternated, their order reversed every other round; one warm-up call each)."""
    rng = np.random.default_rng(seed)
    alive = np.arange(n, dtype=np.int64)
    move = np.full(n, 2.5)  # every radio moved 2.5 m (100 ms at 25 m/s): every pair refreshed
    pos = rng.uniform(0.0, RING_M, (n, 2))
    height = np.full(n, 1.5)
    shadow = np.zeros((n, n))
    normals = rng.standard_normal(n * (n - 1) // 2)
    dist, gain, gain_lin = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))

    def call(t: int) -> float:
        t0 = time.perf_counter()
        refresh_moved_pairs(alive, move, pos, height, shadow, normals, 3.0, 25.0, True, RING_M,
                            20.0, 20.0 * np.log10(5.9), 1.0, 0.0, 0.0, dist, gain, gain_lin, t)
        return time.perf_counter() - t0

    for t in threads:
        call(t)
    got: dict[int, list[float]] = {t: [] for t in threads}
    for r in range(reps):
        for t in (threads if r % 2 else list(reversed(threads))):
            got[t].append(call(t))
    return {t: float(np.median(v)) for t, v in got.items()}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analysis.thread_bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--radios", default="20,30,50,100,200,400,1000",
                    help="comma-separated radio counts (default: %(default)s)")
    ap.add_argument("--reps", type=int, default=15, help="calls per thread count (default 15)")
    args = ap.parse_args(argv)
    many = thread_count()
    threads = [1] if many <= 1 else [1, many]
    print(f"| radios | pairs | 1 thread us | {many} threads us | ratio |")
    print("| --- | --- | --- | --- | --- |")
    for n in (int(x) for x in args.radios.split(",") if x.strip()):
        med = time_refresh(n, threads, max(1, args.reps))
        m1, mt = med[1] * 1e6, med[threads[-1]] * 1e6
        print(f"| {n} | {n * (n - 1) // 2} | {m1:.0f} | {mt:.0f} | {mt / m1:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
