"""``kilotwin analyze``: stiffness, closed-loop stability and threshold tuning of a lattice.

Registered through ``EXTENSIONS`` in twin/cli.py: :func:`register` adds the ``analyze``
parser with its sub-commands ``stiffness``, ``stability`` and ``tune``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from kilotwin.twin.cli_types import existing_file, lattice_size, positive_float


def stiffness_summary(rows: int, cols: int, stiffness_n_per_m: float | None = None) -> dict:
    """Counts and spectrum of the rest shape (LatticeModel, no angular springs)."""
    from kilotwin.analysis.lattice_model import LatticeModel
    from kilotwin.models.kilobot import KilobotParams

    kb = KilobotParams()
    if stiffness_n_per_m is not None:
        kb = dataclasses.replace(kb, spring_stiffness_n_per_m=stiffness_n_per_m)
    model = LatticeModel(rows, cols, kb)
    q = model.rest_state()
    modes = model.zero_modes(q)
    rank = int(np.linalg.matrix_rank(model.rigidity_matrix(q)))
    eig = np.sort(np.concatenate([np.zeros(modes.n_rigid), modes.eigenvalues_n_per_m]))
    return {
        "size": f"{rows}x{cols}",
        "stiffness_n_per_m": kb.spring_stiffness_n_per_m,
        "n_modules": model.n_modules,
        "n_springs": len(model.links),
        "n_dofs": model.n_dofs,
        "rigidity_rank": rank,
        "n_zero_modes": modes.n_floppy + modes.n_rigid,
        "n_rigid_modes": modes.n_rigid,
        "n_floppy_modes": modes.n_floppy,
        "n_shape_modes": modes.n_shape,
        "n_spin_modes": modes.n_spin,
        "eigenvalues": [float(v) for v in eig],
    }


def _stiffness(args: argparse.Namespace) -> int:
    s = stiffness_summary(*args.size, args.stiffness)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(
        f"{s['size']}: {s['n_modules']} modules, {s['n_springs']} springs, rigidity rank "
        f"{s['rigidity_rank']}, zero modes {s['n_zero_modes']} = 3 rigid + "
        f"{s['n_floppy_modes']} floppy ({s['n_shape_modes']} shape, {s['n_spin_modes']} spin)"
    )
    nonzero = [v for v in s["eigenvalues"] if v > 1e-8 * max(s["eigenvalues"])]
    print("lowest non-zero eigenvalues (N/m): " + " ".join(f"{v:.4g}" for v in nonzero[:6]))
    return 0


def _load_params(path: Path | None):
    from kilotwin.controllers.rule_params import RuleParams

    return RuleParams() if path is None else RuleParams.from_file(path)


def _stability(args: argparse.Namespace) -> int:
    from kilotwin.analysis.stability import ClosedLoopMap, MapSettings

    params = _load_params(args.params)
    cmap = ClosedLoopMap(*args.size, MapSettings(mirrored_turn=args.mirrored_turn))
    shapes = ("lattice", "deformed") if args.shape == "both" else (args.shape,)
    results = {shape: cmap.analyse(params, shape).as_dict() for shape in shapes}
    out = dict(results[shapes[0]])
    out["params"] = str(args.params) if args.params else "published"
    out["shapes"] = results
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for shape, r in results.items():
        verdict = "asymptotically stable" if r["margin"] > 0 else "NOT asymptotically stable"
        print(
            f"{r['size']} {shape}: spectral radius {r['spectral_radius']:.4f}, margin "
            f"{r['margin']:+.4f} ({verdict}); drift {1000 * r['drift_m']:.2f} mm/period"
        )
    return 0


def _tune(args: argparse.Namespace) -> int:
    from kilotwin.analysis.tune import TuneSettings, tune

    base = _load_params(args.params)
    result = tune(
        *args.size, args.mode, base=base, tune_settings=TuneSettings(max_iter=args.max_iter)
    )
    path = result.params.to_file(args.out)
    for shape in ("lattice", "deformed"):
        b, a = result.before[shape], result.after[shape]
        print(
            f"{shape}: spectral radius {b.spectral_radius:.4f} -> {a.spectral_radius:.4f}, "
            f"drift {1000 * b.drift_m:.2f} -> {1000 * a.drift_m:.2f} mm/period"
        )
    print(f"wrote {path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``analyze`` and its sub-commands to the kilotwin command line."""
    p = sub.add_parser(
        "analyze",
        help="lattice stiffness, closed-loop stability, threshold tuning",
        description="CasADi analysis of an r x c lattice (docs/analysis.md).",
    )
    p.set_defaults(handler=lambda args: (p.print_help(), 2)[1])
    asub = p.add_subparsers(dest="analysis", metavar="ANALYSIS")

    st = asub.add_parser("stiffness", help="zero modes and stiffness spectrum of the rest shape")
    st.add_argument("--size", type=lattice_size, required=True, help="lattice size RxC, e.g. 3x3")
    st.add_argument("--stiffness", type=positive_float, help="spring stiffness in N/m")
    st.add_argument("--json", action="store_true", help="print JSON")
    st.set_defaults(handler=_stiffness)

    sb = asub.add_parser("stability", help="spectral radius of the closed-loop one-period map")
    sb.add_argument("--size", type=lattice_size, required=True, help="lattice size RxC, e.g. 3x3")
    sb.add_argument("--params", type=existing_file, help="rule parameter file (TOML/JSON)")
    sb.add_argument(
        "--shape", choices=("lattice", "deformed", "both"), default="both", help="default both"
    )
    sb.add_argument("--mirrored-turn", action="store_true", help="swap corrective turns")
    sb.add_argument("--json", action="store_true", help="print JSON")
    sb.set_defaults(handler=_stability)

    tu = asub.add_parser("tune", help="choose thresholds with ipopt and write a parameter file")
    tu.add_argument("--size", type=lattice_size, required=True, help="lattice size RxC, e.g. 3x3")
    tu.add_argument("--mode", choices=("lattice", "deformed"), default="lattice")
    tu.add_argument("--params", type=existing_file, help="starting parameter file")
    tu.add_argument("--max-iter", type=int, default=60, help="ipopt iterations (default 60)")
    tu.add_argument("--out", type=Path, required=True, help="output .toml or .json")
    tu.set_defaults(handler=_tune)
