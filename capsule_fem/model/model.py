"""The model a scene asks for: reference mesh, membrane, Stokes solver, kinematics.

:func:`build_model` turns a validated :class:`~capsule_fem.model.scene.Scene` into a
:class:`Model` holding only the terms the scene needs (no bending object at
kB = 0, no double layer at lambda = 1, no mesh regularisation for elastic
membranes).  The model exposes the integrated *state*: an (n, 3) array of the
node positions, followed, for a drop only, by the separately tracked marker
points (elastic membranes are material surfaces, so their markers are nodes).

Units: lengths a, time 1/gammadot.  The membrane gives loads in G units (sigma
for a drop); the model divides them by the capillary number to get viscous units
(mu gammadot) before the Stokes solve.

Orientation: spheroids are built with their symmetry axis along z and rotated so
that axis becomes ``p = (sin th sin ph, sin th cos ph, cos th)`` for
``orientation_deg = [phi0, theta0]`` (docs/theory.md "Units and conventions") by
``R = Rz(90 deg - phi0) Ry(theta0)``.  For an oblate spheroid p is the (short)
symmetry axis.  A mesh file is used as given (units a) and rotated the same way
(its z axis goes to p).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from capsule_fem.mesh.files import load_mesh
from capsule_fem.mesh.shapes import icosphere, spheroid
from capsule_fem.mesh.surface import SurfaceMesh
from capsule_fem.mesh.topology import edges, incidence_operator, umbrella_operator

from . import _kernels as _mk
from .markers import interpolate_on_surface, locate_on_surface
from .motion import regularised_velocity

__all__ = ["Model", "build_model", "rotation_to_axis", "reference_mesh"]


def rotation_to_axis(phi_deg: float, theta_deg: float) -> np.ndarray:
    """Rotation R with R e_z = (sin th sin ph, sin th cos ph, cos th)."""
    th, ph = np.radians(theta_deg), np.radians(phi_deg)
    b = 0.5 * np.pi - ph
    ry = np.array([[np.cos(th), 0.0, np.sin(th)], [0.0, 1.0, 0.0], [-np.sin(th), 0.0, np.cos(th)]])
    rz = np.array([[np.cos(b), -np.sin(b), 0.0], [np.sin(b), np.cos(b), 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry


def reference_mesh(capsule) -> SurfaceMesh:
    """The rotated rest shape of a ``[capsule]`` section."""
    shape = capsule.shape
    # the node distribution (capsule_fem.mesh.shapes); the defaults give the historic mesh
    mapping, axis_through = capsule.mesh_mapping, capsule.mesh_axis_through
    if shape in ("sphere", "prolate", "oblate"):
        if shape != "sphere" and capsule.aspect_ratio != 1.0:
            mesh = spheroid(capsule.aspect_ratio, capsule.mesh_level, kind=shape, mapping=mapping,
                            axis_through=axis_through)
        elif mapping == "area-equalised":  # on a sphere the only mapping that moves nodes
            mesh = spheroid(1.0, capsule.mesh_level, mapping=mapping, axis_through=axis_through)
        else:
            mesh = icosphere(capsule.mesh_level, axis_through=axis_through)
    else:
        mesh = load_mesh(shape)
    phi0, theta0 = capsule.orientation_deg
    rot = rotation_to_axis(phi0, theta0)
    return SurfaceMesh(mesh.points @ rot.T, mesh.triangles, mesh.name)


def _law(membrane):
    from capsule_fem.membrane.laws import NeoHookean, Skalak, Tension
    if membrane.law == "skalak":
        return Skalak(C=membrane.skalak_C)
    if membrane.law == "neo-hookean":
        return NeoHookean()
    return Tension(tension=1.0)


def _flow(flow):
    from capsule_fem.stokes.flows import PlanarExtension, SimpleShear
    return SimpleShear(shear_rate=1.0) if flow.kind == "simple-shear" else PlanarExtension(rate=1.0)


# the node displacement of the central differences in Model.stiff_jacobian, in units of a
STIFF_FD_STEP = 1e-5


@dataclass
class Model:
    """Physics of one scene; see the module docstring.

    Attributes: ``reference`` (rotated rest mesh), ``membrane``, ``solver``,
    ``capillary_number``, ``viscosity_ratio``, ``is_drop``, ``marker_nodes``
    (node indices of the initial markers), ``regularization`` (drop only).
    """

    reference: SurfaceMesh
    membrane: object
    solver: object
    capillary_number: float
    viscosity_ratio: float
    bending_modulus: float
    is_drop: bool
    marker_nodes: np.ndarray
    regularization: float = 0.0
    volume_correction: bool = False
    law_name: str = ""
    flow_name: str = ""
    _umbrella: object = field(default=None, repr=False)
    _edges: np.ndarray = field(default=None, repr=False)
    _incidence: object = field(default=None, repr=False)
    # (nodes, t, f, u, solver state after the solve, iterations) of the last observe()
    _observed: tuple = field(default=None, repr=False)

    def __post_init__(self):
        self._edges = edges(self.reference.triangles)
        self._incidence = incidence_operator(self.reference.triangles, self.n_nodes)
        if self.is_drop:
            self._umbrella = umbrella_operator(self.reference.triangles, self.n_nodes)

    # ----------------------------------------------------------------- state
    @property
    def n_nodes(self) -> int:
        return self.reference.n_points

    @property
    def triangles(self) -> np.ndarray:
        return self.reference.triangles

    def initial_state(self) -> np.ndarray:
        x = self.reference.points.copy()
        if self.is_drop:
            return np.vstack([x, x[self.marker_nodes]])
        return x

    def nodes(self, state) -> np.ndarray:
        """Node positions (for an elastic membrane the state itself, not a copy)."""
        return state[: self.n_nodes] if self.is_drop else state

    def markers(self, state) -> np.ndarray:
        if self.is_drop:
            return state[self.n_nodes:]
        return state[self.marker_nodes]

    def shortest_edge(self, state) -> float:
        return float(_mk.shortest_edge(np.ascontiguousarray(state[: self.n_nodes]), self._edges))

    def _remove_volume_flux(self, nodes, v):
        # Numba form of kinematics.remove_volume_flux (tested equal in test_step_kernels)
        x = np.ascontiguousarray(nodes, dtype=np.float64)
        vv = np.ascontiguousarray(v, dtype=np.float64)
        out = np.empty_like(vv)
        _mk.remove_volume_flux(x, self.triangles, vv, np.empty_like(x), out)
        return out

    # ------------------------------------------------------------- velocities
    def load_and_velocity(self, nodes, t: float = 0.0):
        """(f_m / Ca, u): membrane load on the fluid (viscous units) and the full
        fluid velocity at the nodes, both (N, 3).

        If :meth:`observe` saw exactly these nodes at this t since the last call, its result
        is returned and the solver's warm start advanced as this solve would have advanced
        it (bitwise the same: the same solve from the same warm start)."""
        obs, self._observed = self._observed, None
        if obs is not None and obs[1] == t and np.array_equal(obs[0], nodes):
            self.solver.set_warm_start(obs[4], iterations=obs[5])
            return obs[2], obs[3]
        f = self.membrane.force_density(nodes) / self.capillary_number
        u = self.solver.velocity(nodes, f, t)
        return f, u

    def observe(self, nodes, t: float = 0.0):
        """(f_m / Ca, u) like :meth:`load_and_velocity`, for observers (diagnostics, VTK):
        the solver's warm start is left as it was, so a run's states do not depend on what
        it records, and the result is kept for the time step that starts at the same state
        (one solve per recorded state instead of two)."""
        obs = self._observed
        if obs is not None and obs[1] == t and np.array_equal(obs[0], nodes):
            return obs[2], obs[3]
        saved = self.solver_state()
        f, u = self.load_and_velocity(nodes, t)
        self._observed = (np.array(nodes), t, f, u, self.solver_state(),
                          self.solver.last_iterations)
        self.restore_solver_state(saved)
        return f, u

    def interpolated_observe(self, nodes, t: float = 0.0, solve: bool = False):
        """(f_m / Ca, u) at nodes that are not a state of the trajectory (an interpolated
        diagnostics record), without a Stokes solve: f_m from the membrane at these nodes, u
        from the solver's kept solutions extrapolated to t (StokesSolver.extrapolated_velocity;
        None at lambda = 1, where the particle stress does not need it), or with ``solve``
        from a solve at these nodes (ABM4's dense output: the extrapolated velocity does not
        fit its membrane load there, docs/reports/performance.md section 17).  Where the solver
        keeps none at lambda != 1, the solve of :meth:`observe` instead.  The solver's warm
        start is left as it was."""
        if self.viscosity_ratio != 1.0 and solve:
            # a solve at these nodes, the trajectory's warm start and observation left alone
            saved, obs = self.solver_state(), self._observed
            try:
                return self.load_and_velocity(nodes, t)
            finally:
                self.restore_solver_state(saved)
                self._observed = obs
        if self.viscosity_ratio != 1.0:
            u = self.solver.extrapolated_velocity(nodes, t)
            if u is None:
                return self.observe(nodes, t)
        else:
            u = None
        return self.membrane.force_density(nodes) / self.capillary_number, u

    def observed_state_velocity(self, state, t: float = 0.0):
        """(d(state)/dt, undo) from the :meth:`observe` of exactly this state at t, or None
        when there is none (or for a drop): the velocity an observer already paid for, bitwise
        :meth:`state_velocity`'s, with the solver's warm start advanced as that solve would
        have advanced it; ``undo()`` puts the observation and the warm start back (for a step
        that is then not taken)."""
        obs = self._observed
        if self.is_drop or obs is None or obs[1] != t or not np.array_equal(obs[0], self.nodes(state)):
            return None
        before = self.solver_state()

        def undo():
            self._observed = obs
            self.restore_solver_state(before)
        return self.state_velocity(state, t), undo

    def velocity(self, points, t: float = 0.0) -> np.ndarray:
        """Full fluid velocity at the node positions ``points`` (N, 3)."""
        return self.load_and_velocity(points, t)[1]

    def state_velocity(self, state, t: float = 0.0) -> np.ndarray:
        """d(state)/dt: nodes with u (elastic) or u.n n + regularisation (drop),
        minus the spurious volume flux when ``volume_correction`` is on; drop markers
        with the full velocity interpolated on the surface."""
        n = self.n_nodes
        nodes = state[:n]
        u = self.velocity(nodes, t)
        if not self.is_drop:
            if self.volume_correction:
                u = self._remove_volume_flux(nodes, u)
            return u
        if self.volume_correction:
            # the markers must see the same correction as the surface they ride on
            u = self._remove_volume_flux(nodes, u)
        w = regularised_velocity(nodes, self.triangles, u, self._umbrella, self.regularization,
                                 self._incidence)
        if self.volume_correction:  # the tangential term may carry a little flux too
            w = self._remove_volume_flux(nodes, w)
        um = interpolate_on_surface(nodes, self.triangles, u, state[n:])
        return np.vstack([w, um])

    @property
    def _stiff_scale(self) -> float:
        """2 / ((1 + lambda) Ca): the single layer's weight in W (:meth:`stiff_jacobian`)."""
        return 2.0 / (1.0 + self.viscosity_ratio) / self.capillary_number

    def stiff_jacobian(self, state):
        """The stiff part W of d(state velocity)/d(state) at ``state``, as a function
        v -> W v on (N, 3) arrays (the implicit step's matrix, capsule_fem.stepping.rosenbrock):

            W v = (2 / (1 + lambda)) S[K v] / Ca,

        with S the single layer at the nodes of ``state`` (its (1/(8 pi)) Int G . f dS) and
        K = df_m/dx the Jacobian of the membrane load, applied by central differences along v.
        Left out, being O(1) in the shear rate and not stiff: the double layer's
        (I - kappa D)^(-1) (close to I on the mesh-scale modes), the derivatives of the
        quadrature and of the undisturbed flow, and the volume-flux correction.  Elastic
        capsules only (a drop's state carries markers and its nodes move by u . n)."""
        if self.is_drop:
            raise ValueError("the implicit step is for elastic capsules (law skalak or neo-hookean)")
        x = np.array(self.nodes(state), dtype=np.float64)
        scale = self._stiff_scale
        load, single_layer = self.membrane.force_density, self.solver.single_layer
        # central differences: a displacement of STIFF_FD_STEP (in units of a) at the node
        # that moves most, so truncation (~ step^2) and round-off (~ 1e-16 / step) stay below
        # 1e-8 of the load's change
        def apply(v):
            big = float(np.abs(v).max())
            if big == 0.0:
                return np.zeros_like(v)
            e = STIFF_FD_STEP / big
            kv = (load(x + e * v) - load(x - e * v)) * (0.5 / e)
            return scale * single_layer(x, kv)
        return apply

    def stiff_preconditioner(self, state, a: float):
        """v -> approximately (I - a W)^-1 v, flattened, for W of :meth:`stiff_jacobian` at
        ``state`` (capsule_fem.model.preconditioner), or None where it cannot be formed."""
        from .preconditioner import local_mobility_preconditioner

        x = np.array(self.nodes(state), dtype=np.float64)
        return local_mobility_preconditioner(self.membrane, x, self.triangles, self._stiff_scale, a)

    def project_markers(self, state) -> np.ndarray:
        """Drop only: put the separately tracked markers back onto the discrete surface
        (their P1-interpolated velocity lets them drift off it by the chord error, about
        0.04 a after 10 strain units at level 2).  Modifies and returns ``state``."""
        if self.is_drop:
            n = self.n_nodes
            nodes = state[:n]
            tri, bary = locate_on_surface(nodes, self.triangles, state[n:])
            state[n:] = np.einsum("kj,kjd->kd", bary, nodes[self.triangles[tri]])
        return state

    # --------------------------------------------------- solver warm start (restart)
    def solver_state(self):
        """What the Stokes solver carries between calls (its GMRES warm start) or None."""
        return self.solver.warm_start

    def restore_solver_state(self, w) -> None:
        """Put back a warm start saved by :meth:`solver_state` (None: no warm start)."""
        self.solver.set_warm_start(w)

    def measure_velocity_cost(self, repeats: int = 3) -> float:
        """Wall seconds of one velocity evaluation at the rest shape (after one warm-up
        call that also loads Numba's compiled kernels).  The solver's warm start is
        restored afterwards, so measuring never changes a run's results."""
        import time
        saved = self.solver_state()
        x = self.initial_state()
        self.state_velocity(x, 0.0)
        t0 = time.perf_counter()
        for _ in range(repeats):
            self.state_velocity(x, 0.0)
        cost = (time.perf_counter() - t0) / repeats
        self.restore_solver_state(saved)
        return cost

    # ------------------------------------------------------------ description
    def describe(self, scheme: str = "ab2", measured_s: float | None = None) -> str:
        """Printable list of the active terms and the expected cost per step
        (``measured_s``: a measured cost of one velocity evaluation, if known)."""
        n = self.n_nodes
        lines = [f"mesh: {self.reference.name}, {n} nodes, {self.reference.n_triangles} triangles"]
        if self.is_drop:
            lines.append("membrane: constant tension (drop); nodes move with u.n plus tangential "
                         f"mesh regularisation (rate {self.regularization:g}); markers tracked "
                         "separately")
        else:
            lines.append(f"membrane: {self.law_name} shear/area elasticity (P1 FEM)")
        if self.bending_modulus > 0:
            lines.append(f"bending: Helfrich, kB = {self.bending_modulus:g}")
        else:
            lines.append("bending: off (kB = 0)")
        lam = self.viscosity_ratio
        if lam == 1.0:
            lines.append(f"fluid: {self.flow_name}, lambda = 1: single layer only")
        else:
            lines.append(f"fluid: {self.flow_name}, lambda = {lam:g}: single layer + double layer "
                         "(GMRES, warm-started)")
        # rough costs of one evaluation behind this estimate (their measurements:
        # docs/reports/performance.md, section 1): the dense Stokeslet sum scales as N^2,
        # the membrane forces as N.
        stokes_ms = 0.06 * (n / 162.0) ** 2
        if lam != 1.0:
            stokes_ms *= 6.0  # operator assembly + a few GMRES iterations (benchmarks/stokes.py)
        membrane_ms = 0.05 * n / 162.0
        if self.volume_correction:
            lines.append("volume correction: on (spurious normal flux removed from the node velocity)")
        evals = 2 if scheme in ("rk2", "abm4") else 1
        if measured_s is None:
            lines.append(f"time stepping: {scheme}, {evals} velocity evaluation(s) per step; expected "
                         f"~{evals * (stokes_ms + membrane_ms) + 0.1:.2g} ms per step "
                         "(Stokes + membrane + bookkeeping, estimate)")
        else:
            lines.append(f"time stepping: {scheme}, {evals} velocity evaluation(s) per step; expected "
                         f"~{evals * 1e3 * measured_s + 0.15:.2g} ms per step (measured "
                         f"{1e3 * measured_s:.2g} ms per evaluation + ~0.15 ms guards and bookkeeping)")
        return "\n".join(lines)


def _spontaneous_curvature(scene, ref):
    """membrane.spontaneous_curvature for the Membrane: as given (a number halved under
    mean_curvature_convention = "sum", our H being half its kappa_H), except "rest-analytic",
    c0 = -2H of the exact rest sphere or spheroid at the nodes of the rotated rest mesh
    ``ref`` (capsule_fem.membrane.bending.spheroid_spontaneous_curvature)."""
    c0 = scene.membrane.spontaneous_curvature
    if isinstance(c0, float):
        # "sum": (K_B/2)(2 (k1 + k2) + c0)^2 = (4 K_B / 2)(2H + c0 / 2)^2 in our H
        return c0 / 2.0 if scene.membrane.mean_curvature_convention == "sum" else c0
    if c0 != "rest-analytic":
        return c0
    from capsule_fem.membrane.bending import spheroid_spontaneous_curvature
    from capsule_fem.mesh.shapes import spheroid_semi_axes
    cap = scene.capsule
    if cap.shape == "sphere" or (cap.shape in ("prolate", "oblate") and cap.aspect_ratio == 1.0):
        return spheroid_spontaneous_curvature(ref.points, np.ones(3))   # 2 everywhere
    if cap.shape not in ("prolate", "oblate"):
        raise ValueError(f'spontaneous_curvature "rest-analytic" needs a sphere or spheroid rest '
                         f'shape, got the mesh file {cap.shape}')
    return spheroid_spontaneous_curvature(ref.points, spheroid_semi_axes(cap.aspect_ratio, cap.shape),
                                          rotation_to_axis(*cap.orientation_deg))


def build_model(scene) -> Model:
    """Build the :class:`Model` of a validated scene."""
    from capsule_fem.membrane.membrane import Membrane
    from capsule_fem.stokes.single_layer_density import make_solver

    from .markers import marker_nodes

    ref = reference_mesh(scene.capsule)
    m = scene.membrane
    drop = m.law == "tension"
    kb = m.bending_modulus * m.bending_scale   # effective K_B of our convention (mean curvature H)
    membrane = Membrane(ref, _law(m), bending_modulus=kb,
                        spontaneous_curvature=_spontaneous_curvature(scene, ref),
                        bending_force=m.bending_force,
                        spontaneous_curvature_laplacian=m.spontaneous_curvature_laplacian)
    solver = make_solver(ref, viscosity_ratio=scene.flow.viscosity_ratio, flow=_flow(scene.flow),
                         formulation=scene.flow.formulation,
                         single_layer_rule=scene.flow.single_layer_rule)
    # markers on the rest shape's symmetry axis (p) and equator; for a sphere the
    # axis is the vorticity axis z, so the equator markers show tank-treading.
    if scene.capsule.shape == "sphere" or (scene.capsule.shape in ("prolate", "oblate")
                                           and scene.capsule.aspect_ratio == 1.0):
        axis = None
    else:
        axis = rotation_to_axis(*scene.capsule.orientation_deg)[:, 2]
        if scene.capsule.shape not in ("prolate", "oblate"):
            axis = None  # a mesh file: let marker_nodes find its axes
    markers = marker_nodes(ref.points, axis=axis)
    return Model(reference=ref, membrane=membrane, solver=solver,
                 capillary_number=scene.flow.capillary_number,
                 viscosity_ratio=scene.flow.viscosity_ratio,
                 bending_modulus=kb, is_drop=drop, marker_nodes=markers,
                 regularization=scene.capsule.mesh_regularization if drop else 0.0,
                 volume_correction=scene.time.volume_correction,
                 law_name=m.law, flow_name=scene.flow.kind)
