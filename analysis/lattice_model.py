"""CasADi model of the r x c lattice: elastic energy, forces, stiffness and zero modes.

Same geometry and parameters as the MJCF builder (:mod:`kilotwin.models.lattice`):
one spring per 4-neighbour pair between the anchor points of the two ring holders
(anchors at 45/135/225/315 deg from each module's heading, rotating with it),
tendon law ``0.5 k (L - L0)^2`` in tension and compression (MuJoCo ``springlength``
with one value). State per module, in module-ID order: ``(x, y, theta)`` in the
lattice frame (x towards E, y towards N, metres; theta the heading in radians, 3 pi/4
= lattice NW in the rest shape). Optional angular springs ``0.5 k_a (a - a_ref)^2`` on
the centre-to-centre angles between adjacent links model active shape control.

Why the zero modes look as they do, and the counts, are in docs/analysis.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from kilotwin.controllers.geometry import GEOMETRY
from kilotwin.controllers.geometry import position_class as geometry_class
from kilotwin.controllers.target_shape import rhombus_side
from kilotwin.models import checks
from kilotwin.models.kilobot import KilobotParams
from kilotwin.models.lattice import ANCHOR_TOWARDS, LatticeLayout, layout_problems
from kilotwin.twin.measures import ADJACENT_LINK_PAIRS, LinkAngle, link_angles

REST_HEADING_RAD = 0.75 * math.pi  # every module faces lattice NW (spec 2.1)
_OPPOSITE = {"E": "W", "S": "N", "W": "E", "N": "S"}
AngleSubset = Literal["none", "all", "white", "blue"]
ANGLE_SUBSETS: tuple[AngleSubset, ...] = ("none", "all", "white", "blue")
_CCW_PAIR = {frozenset(pair): pair for pair in ADJACENT_LINK_PAIRS}
# The rule controller's tables (controllers.geometry, spec 2.1), angle pairs in CCW order.
WHITE_CLASSES = frozenset(cls.name for cls, g in GEOMETRY.items() if g.is_white)
CONTROLLED_PAIRS = {
    cls.name: tuple(_CCW_PAIR[frozenset(pair)] for pair in g.angles) for cls, g in GEOMETRY.items()
}


def position_class(rows: int, cols: int, module_id: int) -> str:
    """Position class P1..P9 of a module (spec 2.1: numpad layout, P1 the front corner)."""
    cls = geometry_class(module_id, rows, cols)  # raises for chains and out-of-range IDs
    if cls is None:
        raise checks.ParameterError(["rows, cols: a 1 x 1 robot has no position class"])
    return cls.name


def controlled_angles(rows: int, cols: int, which: AngleSubset = "all") -> list[LinkAngle]:
    """The link angles the rule controller keeps (spec 2.1 table), for a subset of modules.

    ``which``: "none", "all", "white" (P1, P5, P9: angles along the motion axis) or
    "blue" (the other classes: angles across it).
    """
    if which not in ANGLE_SUBSETS:
        raise checks.ParameterError(
            [
                f"which: expected one of {ANGLE_SUBSETS}, got {which!r}"
                + checks.suggest(str(which), ANGLE_SUBSETS)
            ]
        )
    checks.raise_if(layout_problems(rows, cols), "lattice size")
    if which == "none" or rows == 1:
        return []
    out = []
    for module_id in range(1, rows * cols + 1):
        cls = position_class(rows, cols, module_id)
        if which == "white" and cls not in WHITE_CLASSES:
            continue
        if which == "blue" and cls in WHITE_CLASSES:
            continue
        out.extend(LinkAngle(module_id, a, b) for a, b in CONTROLLED_PAIRS[cls])
    return out


def bracing_shape_floppy_count(rows: int, cols: int, braced: Sequence[LinkAngle]) -> int:
    """Shape floppy modes of the rest (square) lattice with the given angles held fixed.

    Bolker-Crapo bracing: a square grid's mechanisms are row-gap slides a_i and
    column-gap slides b_j; holding any corner angle of cell (i, j) imposes a_i + b_j = 0,
    so the count is (connected components of the bipartite row-gap/column-gap graph of
    braced cells) - 1.
    """
    checks.raise_if(layout_problems(rows, cols), "lattice size")
    if rows == 1:
        return 0
    parent = list(range((rows - 1) + (cols - 1)))

    def find(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for angle in braced:
        i, j = angle.cell(cols)
        parent[find(i)] = find(rows - 1 + j)
    return len({find(k) for k in range(len(parent))}) - 1


@dataclass(frozen=True)
class AngleSprings:
    """Angular springs on the model's link angles: stiffness (N m/rad^2, 0 = off) and reference."""

    stiffness_n_m_per_rad2: np.ndarray
    reference_rad: np.ndarray


@dataclass(frozen=True)
class ModeAnalysis:
    """Zero-mode split of a stiffness matrix: 3 rigid-body modes and the internal spectrum.

    Coordinates are scaled: the heading enters as ``rotation_scale_m * theta`` (the arc
    travelled by an anchor), so every eigenvalue is in N/m.
    """

    eigenvalues_n_per_m: np.ndarray  # internal spectrum (3N - 3 values), ascending
    floppy_modes: np.ndarray  # (3N, n_floppy), orthonormal, shape modes first
    rigid_modes: np.ndarray  # (3N, 3): x, y translations and rotation, orthonormalised
    n_shape: int  # floppy modes that change centre-to-centre geometry
    n_spin: int  # floppy modes that only turn modules (centres fixed up to a rigid motion)
    zero_tol_n_per_m: float
    rigid_residual_n_per_m: float  # max |H r| over the rigid modes (0 at an equilibrium)
    rotation_scale_m: float

    @property
    def n_rigid(self) -> int:
        """Rigid-body modes (always 3 in the plane)."""
        return self.rigid_modes.shape[1]

    @property
    def n_floppy(self) -> int:
        """Internal zero modes: n_shape + n_spin."""
        return self.floppy_modes.shape[1]

    @property
    def n_unstable(self) -> int:
        """Internal modes with negative stiffness (below -tolerance)."""
        return int(np.sum(self.eigenvalues_n_per_m < -self.zero_tol_n_per_m))

    def lowest_nonzero(self, count: int = 5) -> np.ndarray:
        """The ``count`` smallest internal eigenvalues above the zero tolerance (N/m)."""
        ev = self.eigenvalues_n_per_m
        return ev[ev > self.zero_tol_n_per_m][:count]

    def mode_displacements(
        self, index: int, *, remove_rigid: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Floppy mode ``index`` as ((N, 2) centre displacement, (N,) heading change in rad).

        With ``remove_rigid`` the rigid motion that best fits the centre displacements is
        subtracted (still a zero mode), so what is left is the shape change and the spins.
        """
        v = self.floppy_modes[:, index].copy()
        if remove_rigid:
            pos = np.ones(v.size, dtype=bool)
            pos[2::3] = False
            coef, *_ = np.linalg.lstsq(self.rigid_modes[pos], v[pos], rcond=None)
            v -= self.rigid_modes @ coef
        v = v.reshape(-1, 3)
        return v[:, :2], v[:, 2] / self.rotation_scale_m


class LatticeModel:
    """Elastic model of an r x c lattice; CasADi Functions are built once in the constructor."""

    def __init__(self, rows: int, cols: int, params: KilobotParams | None = None):
        problems = layout_problems(rows, cols)
        params = params or KilobotParams()
        problems += params.problems()
        checks.raise_if(problems, "lattice model")
        self.rows, self.cols, self.params = rows, cols, params
        self.layout = LatticeLayout(rows, cols, params.rest_spacing_m, REST_HEADING_RAD, (0, 0))
        self.links = self.layout.links()
        self.angles = link_angles(rows, cols)
        self.n_modules = rows * cols
        self.n_dofs = 3 * self.n_modules
        self._build()

    # ---- construction -------------------------------------------------------------
    def _build(self) -> None:
        p = self.params
        anchors = p.anchor_positions_m()
        n, n_s, n_a = self.n_modules, len(self.links), len(self.angles)
        q = ca.MX.sym("q", self.n_dofs)
        ka = ca.MX.sym("k_a", n_a)
        ref = ca.MX.sym("a_ref", n_a)
        big_q = ca.reshape(q, 3, n)
        energy = ca.MX(0)
        lengths = ca.MX(0, 1)
        link_angle = ca.MX(0, 1)
        if n_s:
            ia = [a - 1 for a, _, _ in self.links]
            ib = [b - 1 for _, b, _ in self.links]
            anc_a = np.array([anchors[ANCHOR_TOWARDS[d]] for _, _, d in self.links]).T
            anc_b = np.array([anchors[ANCHOR_TOWARDS[_OPPOSITE[d]]] for _, _, d in self.links]).T
            spring = _spring_element(p.spring.stiffness_n_per_m, p.spring.rest_length_m)
            length_row, energy_row = spring.map(n_s)(
                big_q[:, ia], big_q[:, ib], ca.DM(anc_a), ca.DM(anc_b)
            )
            energy += ca.sum2(energy_row)
            lengths = length_row.T
        if n_a:
            ic = [a.module_id - 1 for a in self.angles]
            ends = np.array([a.neighbour_ids(self.cols) for a in self.angles]) - 1
            angle_map = _angle_element().map(n_a)
            corners = (big_q[:2, ic], big_q[:2, list(ends[:, 0])], big_q[:2, list(ends[:, 1])])
            _, energy_row = angle_map(*corners, ka.T, ref.T)
            energy += ca.sum2(energy_row)
            link_angle = angle_map(*corners, ca.DM.zeros(1, n_a), ca.DM.zeros(1, n_a))[0].T
        hess, grad = ca.hessian(energy, q)
        args, names = [q, ka, ref], ["q", "k_a", "a_ref"]
        self._energy_fn = ca.Function("energy", args, [energy], names, ["E"])
        self._grad_fn = ca.Function("gradient", args, [grad], names, ["g"])
        self._hess_fn = ca.Function("hessian", args, [hess], names, ["H"])
        self._lengths_fn = ca.Function(
            "spring_lengths", [q], [lengths, ca.jacobian(lengths, q)], ["q"], ["L", "J"]
        )
        self._angles_fn = ca.Function("link_angles", [q], [link_angle], ["q"], ["a"])

    # ---- states -------------------------------------------------------------------
    def state(
        self, xy_m: np.ndarray, heading_rad: float | np.ndarray = REST_HEADING_RAD
    ) -> np.ndarray:
        """State vector (x1, y1, th1, x2, ...) from (N, 2) positions and headings."""
        xy = np.asarray(xy_m, dtype=float).reshape(self.n_modules, 2)
        th = np.broadcast_to(np.asarray(heading_rad, dtype=float), (self.n_modules,))
        return np.column_stack([xy, th]).ravel()

    def rest_state(self) -> np.ndarray:
        """Every spring at rest, square cells, all modules facing NW (the builder's layout)."""
        return self.state(self.layout.lattice_xy_m())

    def prestressed_state(self, extra_spacing_m: float = 0.005) -> np.ndarray:
        """Square lattice with centre spacing rest + ``extra_spacing_m``: every spring stretched.

        Not an equilibrium of the free lattice (boundary modules are pulled inwards, held
        in the twin by floor friction); see ModeAnalysis.rigid_residual_n_per_m.
        """
        return self.rhombus_state(0.0, self.params.rest_spacing_m + extra_spacing_m)

    def rhombus_state(self, alpha_deg: float, spacing_m: float | None = None) -> np.ndarray:
        """Lattice of rhombi: angles 90 - alpha along the motion axis, 90 + alpha across it.

        The deformed target shape (``controllers.target_shape``, the one definition the rule
        controller's deformed references come from): headings stay along the motion axis
        (lattice NW, 3 pi/4); every cell is a rhombus symmetric about the motion axis,
        elongated along it (white angles 90 - alpha, blue 90 + alpha). The anchors then sit
        alpha/2 off the link line, so by default the side is the one at which every spring
        is at its rest length (a zero-energy shape).
        """
        if spacing_m is None:
            spacing_m = self.rhombus_rest_side_m(alpha_deg)
        half = 0.5 * math.radians(90.0 - alpha_deg)
        u = np.array([-1.0, 1.0]) / math.sqrt(2.0)  # motion axis (lattice NW)
        v = np.array([1.0, 1.0]) / math.sqrt(2.0)  # its right-hand side (lattice NE)
        east = spacing_m * (-math.cos(half) * u + math.sin(half) * v)
        south = spacing_m * (-math.cos(half) * u - math.sin(half) * v)
        rc = np.array([self.layout.row_col(i) for i in self.layout.module_ids()], dtype=float)
        xy = rc[:, 1:2] * east + rc[:, 0:1] * south
        return self.state(xy - xy.mean(axis=0))

    def rhombus_state_expr(self, alpha_rad: ca.MX | ca.SX) -> ca.MX | ca.SX:
        """:meth:`rhombus_state` at the rest side as a CasADi expression of a symbolic alpha
        (rad), so the tuner can optimise alpha with the nominal shape following it."""
        p = self.params
        spacing = rhombus_side(alpha_rad, p.anchor_radius_m, p.spring.rest_length_m)
        half = 0.25 * math.pi - 0.5 * alpha_rad
        u = np.array([-1.0, 1.0]) / math.sqrt(2.0)
        v = np.array([1.0, 1.0]) / math.sqrt(2.0)
        east = spacing * (-ca.cos(half) * ca.DM(u) + ca.sin(half) * ca.DM(v))
        south = spacing * (-ca.cos(half) * ca.DM(u) - ca.sin(half) * ca.DM(v))
        rc = np.array([self.layout.row_col(i) for i in self.layout.module_ids()], dtype=float)
        rc -= rc.mean(axis=0)
        parts = []
        for r, c in rc:
            parts += [c * east + r * south, ca.DM([REST_HEADING_RAD])]
        return ca.vertcat(*parts)

    def rhombus_rest_side_m(self, alpha_deg: float) -> float:
        """Centre spacing of the alpha-rhombus (headings NW) at which every spring is at rest:
        the deformed target shape of ``controllers.target_shape`` on this model's springs."""
        p = self.params
        try:
            return rhombus_side(math.radians(alpha_deg), p.anchor_radius_m, p.spring.rest_length_m)
        except ValueError as err:
            raise checks.ParameterError(
                [f"alpha_deg: {alpha_deg} leaves no rest-length rhombus"]
            ) from err

    def angle_springs(
        self,
        which: AngleSubset = "all",
        stiffness_n_m_per_rad2: float | None = None,
        alpha_deg: float = 0.0,
    ) -> AngleSprings:
        """Angular springs on the controlled angles of ``which`` modules, with references.

        References are 90 - alpha for angles along the motion axis (white) and 90 + alpha
        across it (blue), spec 2.4. Default stiffness k * rest_spacing^2, so a cell shear
        costs as much per radian as a spring stretched by one spacing per radian.
        """
        if stiffness_n_m_per_rad2 is None:
            p = self.params
            stiffness_n_m_per_rad2 = p.spring.stiffness_n_per_m * p.rest_spacing_m**2
        chosen = set(controlled_angles(self.rows, self.cols, which))
        ka = np.array([stiffness_n_m_per_rad2 if a in chosen else 0.0 for a in self.angles])
        sign = np.array([-1.0 if a.along_motion_axis else 1.0 for a in self.angles])
        ref = np.radians(90.0 + sign * alpha_deg)
        return AngleSprings(ka, ref)

    # ---- evaluation ---------------------------------------------------------------
    def _args(self, q: np.ndarray, springs: AngleSprings | None) -> list[np.ndarray]:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n_dofs,):
            raise checks.ParameterError([f"q: expected shape ({self.n_dofs},), got {q.shape}"])
        if springs is None:
            zero = np.zeros(len(self.angles))
            return [q, zero, zero + 0.5 * math.pi]
        return [q, springs.stiffness_n_m_per_rad2, springs.reference_rad]

    def energy(self, q: np.ndarray, springs: AngleSprings | None = None) -> float:
        """Elastic energy (J) of springs and angular springs."""
        return float(self._energy_fn(*self._args(q, springs)))

    def gradient(self, q: np.ndarray, springs: AngleSprings | None = None) -> np.ndarray:
        """dE/dq, (3N,): N on positions, N m on headings."""
        return np.asarray(self._grad_fn(*self._args(q, springs))).ravel()

    def forces(self, q: np.ndarray, springs: AngleSprings | None = None) -> np.ndarray:
        """Generalised elastic forces -dE/dq, reshaped (N, 3): (Fx, Fy, torque)."""
        return -self.gradient(q, springs).reshape(self.n_modules, 3)

    def hessian(self, q: np.ndarray, springs: AngleSprings | None = None) -> np.ndarray:
        """Stiffness matrix d2E/dq2, dense (3N, 3N), in state units."""
        return np.asarray(ca.densify(self._hess_fn(*self._args(q, springs))))

    def spring_lengths(self, q: np.ndarray) -> np.ndarray:
        """Anchor-to-anchor length of every spring (m), in ``links`` order."""
        return np.asarray(self._lengths_fn(self._args(q, None)[0])[0]).ravel()

    def rigidity_matrix(self, q: np.ndarray) -> np.ndarray:
        """dL/dq, (n_springs, 3N): how each spring length changes with the state."""
        return np.asarray(ca.densify(self._lengths_fn(self._args(q, None)[0])[1]))

    def link_angle_values_rad(self, q: np.ndarray) -> np.ndarray:
        """Signed CCW centre-to-centre link angles (rad), in ``angles`` order."""
        return np.asarray(self._angles_fn(self._args(q, None)[0])).ravel()

    # ---- zero modes ---------------------------------------------------------------
    def rigid_modes(self, q: np.ndarray, rotation_scale_m: float | None = None) -> np.ndarray:
        """Orthonormal (3N, 3) basis of rigid motions at ``q`` in scaled coordinates."""
        scale = rotation_scale_m or self.params.anchor_radius_m
        s = np.asarray(q, dtype=float).reshape(self.n_modules, 3)
        xy = s[:, :2] - s[:, :2].mean(axis=0)
        one, zero = np.ones(self.n_modules), np.zeros(self.n_modules)
        tx = np.column_stack([one, zero, zero]).ravel()
        ty = np.column_stack([zero, one, zero]).ravel()
        rot = np.column_stack([-xy[:, 1], xy[:, 0], scale * one]).ravel()
        basis, _ = np.linalg.qr(np.column_stack([tx, ty, rot]))
        return basis

    def rigid_and_complement(
        self, q: np.ndarray, rotation_scale_m: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(rigid (3N, 3), complement (3N, 3N - 3)): orthonormal bases of the rigid motions
        at ``q`` and of their orthogonal complement, in scaled coordinates."""
        rigid = self.rigid_modes(q, rotation_scale_m)
        full, _ = np.linalg.qr(rigid, mode="complete")
        return rigid, full[:, 3:]

    def zero_modes(
        self,
        q: np.ndarray,
        springs: AngleSprings | None = None,
        *,
        rotation_scale_m: float | None = None,
        rel_tol: float = 1e-8,
    ) -> ModeAnalysis:
        """Split the stiffness at ``q`` into rigid-body modes, floppy modes and the rest.

        The rigid modes are spanned analytically; the internal spectrum is that of H
        restricted to their orthogonal complement (at an equilibrium this is exactly the
        rest of H's spectrum). Zero means below ``rel_tol`` times the largest |eigenvalue|.
        """
        scale = rotation_scale_m or self.params.anchor_radius_m
        d = np.tile([1.0, 1.0, 1.0 / scale], self.n_modules)
        hs = self.hessian(q, springs) * np.outer(d, d)
        rigid, comp = self.rigid_and_complement(q, scale)
        ev, vec = np.linalg.eigh(comp.T @ hs @ comp)
        top = float(np.max(np.abs(ev))) if ev.size else 0.0
        tol = rel_tol * max(top, self.params.spring.stiffness_n_per_m)
        floppy = comp @ vec[:, np.abs(ev) <= tol]
        floppy, n_shape = self._order_by_shape_content(floppy, rigid)
        residual = float(np.max(np.linalg.norm(hs @ rigid, axis=0)))
        return ModeAnalysis(
            eigenvalues_n_per_m=ev,
            floppy_modes=floppy,
            rigid_modes=rigid,
            n_shape=n_shape,
            n_spin=floppy.shape[1] - n_shape,
            zero_tol_n_per_m=tol,
            rigid_residual_n_per_m=residual,
            rotation_scale_m=scale,
        )

    def _order_by_shape_content(
        self, floppy: np.ndarray, rigid: np.ndarray
    ) -> tuple[np.ndarray, int]:
        """Rotate the floppy basis so that modes moving centres non-rigidly come first."""
        if floppy.shape[1] == 0:
            return floppy, 0
        pos = np.ones(self.n_dofs, dtype=bool)
        pos[2::3] = False
        rigid_pos, _ = np.linalg.qr(rigid[pos])
        w = floppy[pos] - rigid_pos @ (rigid_pos.T @ floppy[pos])
        _, sv, vt = np.linalg.svd(w, full_matrices=False)
        n_shape = int(np.sum(sv > 1e-6))
        return floppy @ vt.T, n_shape


def _spring_element(stiffness_n_per_m: float, rest_length_m: float) -> ca.Function:
    """One spring between the anchors of two modules: (qa, qb, anchor_a, anchor_b) -> (L, E)."""
    qa, qb = ca.SX.sym("qa", 3), ca.SX.sym("qb", 3)
    aa, ab = ca.SX.sym("aa", 2), ca.SX.sym("ab", 2)
    d = qb[:2] + _rotate(qb[2], ab) - qa[:2] - _rotate(qa[2], aa)
    length = ca.sqrt(ca.dot(d, d))
    energy = 0.5 * stiffness_n_per_m * (length - rest_length_m) ** 2
    return ca.Function("spring", [qa, qb, aa, ab], [length, energy])


def _angle_element() -> ca.Function:
    """CCW angle at p from link p->p1 to p->p2 and its spring: (p, p1, p2, k_a, ref) -> (a, E)."""
    p, p1, p2 = ca.SX.sym("p", 2), ca.SX.sym("p1", 2), ca.SX.sym("p2", 2)
    ka, ref = ca.SX.sym("k_a"), ca.SX.sym("ref")
    v1, v2 = p1 - p, p2 - p
    angle = ca.atan2(v1[0] * v2[1] - v1[1] * v2[0], ca.dot(v1, v2))
    return ca.Function("angle", [p, p1, p2, ka, ref], [angle, 0.5 * ka * (angle - ref) ** 2])


def _rotate(theta: ca.SX, v: ca.SX) -> ca.SX:
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(c * v[0] - s * v[1], s * v[0] + c * v[1])


def rigidity_by_subset(
    rows: int,
    cols: int,
    shape: Literal["rest", "prestressed", "deformed"] = "rest",
    *,
    params: KilobotParams | None = None,
    alpha_deg: float = 50.0,
    extra_spacing_m: float = 0.005,
    subsets: Sequence[AngleSubset] = ANGLE_SUBSETS,
    model: LatticeModel | None = None,
) -> dict[str, ModeAnalysis]:
    """Zero modes with angular springs on each subset of controlled angles.

    A subset makes the lattice shape-rigid when ``n_shape == 0`` and fully rigid when
    ``n_floppy == 0``. The deformed shape uses references 90 -/+ alpha.
    """
    model = model or LatticeModel(rows, cols, params)
    if shape == "rest":
        q, alpha = model.rest_state(), 0.0
    elif shape == "prestressed":
        q, alpha = model.prestressed_state(extra_spacing_m), 0.0
    elif shape == "deformed":
        q, alpha = model.rhombus_state(alpha_deg), alpha_deg
    else:
        raise checks.ParameterError(
            [f"shape: expected 'rest', 'prestressed' or 'deformed', got {shape!r}"]
        )
    return {
        which: model.zero_modes(q, model.angle_springs(which, alpha_deg=alpha)) for which in subsets
    }
