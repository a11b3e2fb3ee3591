"""The compiled kernels (petgran/rheology/kernels.py) against the numpy forms of
petgran/rheology.py on random points, as many as silo Mesh 4 has:
median milliseconds of 20 calls each (the in-place projection timed with
the copy of its input).

    python scripts/bench_kernels.py [--points 246774]
"""
import argparse
import time

import petgran  # noqa: F401  (first: one BLAS thread)
import numpy as np

from petgran.rheology import drucker_prager as rheology, kernels
from petgran.io.output import machine


def median_ms(function, repeats=20):
    function()                      # compiled (or read from the cache) outside the timing
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=246774, help="constraint points (Mesh 4: 246774)")
    n = parser.parse_args().points
    rng = np.random.default_rng(0)
    lam, gamma = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    mu, bi, xi = np.full(n, 0.5), np.zeros(n), rng.uniform(0.5, 1.5, n)
    work = lam.copy()
    pairs = {
        "projection": (lambda: rheology.project_cone(lam, mu, bi),
                       lambda: (np.copyto(work, lam), kernels.project_friction_cone(work, mu))),
        "inner residual": (lambda: np.linalg.norm(rheology.project_cone(lam - xi[:, None] * gamma, mu, bi) - lam,
                                                  axis=1).max(),
                           lambda: kernels.inner_residual(lam, gamma, xi, mu)),
        "Fischer-Burmeister residual": (lambda: np.linalg.norm(rheology.fischer_burmeister(lam, gamma, mu, xi),
                                                               axis=1).max(),
                                        lambda: kernels.fischer_burmeister(lam, gamma, xi, mu)),
        "Alart-Curnier residual": (lambda: np.linalg.norm(rheology.f_ac(lam, gamma, mu, bi, xi, xi), axis=1).max(),
                                   lambda: kernels.alart_curnier(lam, gamma, xi, mu, bi)),
    }
    info = machine()
    print(f"{n} points, {info['cpu']}: median ms of 20 calls")
    print("| kernel | numpy (rheology) | compiled (kernels) | ratio |\n|---|---|---|---|")
    for name, (numpy_form, compiled) in pairs.items():
        slow, fast = median_ms(numpy_form), median_ms(compiled)
        print(f"| {name} | {slow:.2f} | {fast:.2f} | {slow / fast:.1f} |")


if __name__ == "__main__":
    main()
