"""Wall time of the lattice analysis (zero modes 7x7 < 1 s, 20x20 < 10 s; stability 7x7 < 5 s).

Run: ``python3 bench/analysis_speed.py [--sizes 7x7 20x20] [--repeat 3]``. Build = the
CasADi Functions (once per size); eval = Hessian + zero modes at the rest shape, best
of ``repeat``; total = build + one eval, what a first analysis of a new size costs.
Stability (``--stability-sizes``, default 7x7): one evaluation of the closed-loop map's
reduced spectrum at the rest lattice with the published thresholds, from scratch
(build of the map, its Jacobian and the eigenvalues), target 7x7 < 5 s.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Sequence

from kilotwin.analysis.lattice_model import LatticeModel
from kilotwin.analysis.stability import ClosedLoopMap
from kilotwin.cli.arguments import size

TARGETS_S = {(7, 7): 1.0, (20, 20): 10.0}
STABILITY_TARGETS_S = {(7, 7): 5.0}


def time_size(rows: int, cols: int, repeat: int = 3) -> dict[str, float]:
    """Seconds to build the model, and best-of-``repeat`` Hessian and zero-mode times."""
    t0 = time.perf_counter()
    model = LatticeModel(rows, cols)
    build = time.perf_counter() - t0
    q = model.rest_state()
    hess, modes, n_floppy = float("inf"), float("inf"), -1
    for _ in range(repeat):
        t0 = time.perf_counter()
        model.hessian(q)
        t1 = time.perf_counter()
        n_floppy = model.zero_modes(q).n_floppy  # includes its own Hessian evaluation
        t2 = time.perf_counter()
        hess, modes = min(hess, t1 - t0), min(modes, t2 - t1)
    return {"build_s": build, "hessian_s": hess, "zero_modes_s": modes, "floppy": n_floppy}


def time_stability(rows: int, cols: int) -> dict[str, float]:
    """Seconds for one stability evaluation from scratch, split into build and evaluation."""
    from kilotwin.controllers.rule_params import RuleParams

    t0 = time.perf_counter()
    cmap = ClosedLoopMap(rows, cols)
    t1 = time.perf_counter()
    result = cmap.analyse(RuleParams(), "lattice")
    t2 = time.perf_counter()
    return {"build_s": t1 - t0, "eval_s": t2 - t1, "rho": result.spectral_radius}


def _verdict(total_s: float, target_s: float | None) -> str:
    """The line's ending: whether ``total_s`` meets the size's target, if it has one."""
    return "" if target_s is None else f"  target < {target_s:g} s: {total_s < target_s}"


def main(argv: Sequence[str] | None = None) -> int:
    """Print one line per size."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=size, nargs="+", default=[(7, 7), (20, 20)])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--stability-sizes", type=size, nargs="*", default=[(7, 7)])
    args = parser.parse_args(argv)
    print(f"# {platform.processor() or platform.machine()}, python {platform.python_version()}")
    for rows, cols in args.sizes:
        t = time_size(rows, cols, args.repeat)
        total = t["build_s"] + t["zero_modes_s"]
        verdict = _verdict(total, TARGETS_S.get((rows, cols)))
        print(
            f"{rows}x{cols}: dofs {3 * rows * cols}, build {t['build_s']:.3f} s, "
            f"hessian {t['hessian_s']:.3f} s, zero modes {t['zero_modes_s']:.3f} s, "
            f"total {total:.3f} s, floppy {t['floppy']:.0f}{verdict}"
        )
    for rows, cols in args.stability_sizes:
        t = time_stability(rows, cols)
        total = t["build_s"] + t["eval_s"]
        verdict = _verdict(total, STABILITY_TARGETS_S.get((rows, cols)))
        print(
            f"stability {rows}x{cols}: build {t['build_s']:.3f} s, jacobian + eig "
            f"{t['eval_s']:.3f} s, total {total:.3f} s, rho {t['rho']:.4f}{verdict}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
