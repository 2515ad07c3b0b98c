"""Measure every validation case and write docs/data/validation_cases.csv, the one table
behind docs/guide/validation.md.

    python scripts/validation_table.py               # every case but the slow ones (minutes)
    python scripts/validation_table.py --slow        # also the `make validate` runs (long)
    python scripts/validation_table.py --only AREA   # re-measure one area, keep the other rows

Each case is measured by the computation its test makes, through the test module's own
helpers where it has them (``tests/`` is put on ``sys.path`` as ``tests/conftest.py`` does),
so a measured value is what the test sees.  The cases of the paper (Zhang & Graham, Phys.
Rev. Fluids 5, 023603, 2020, Section III) take hours each: their values are read from
docs/data/reproduction_table.csv (written by examples/paper/report.py from the long runs),
not re-run.  Rows of an area not re-measured, and slow rows without ``--slow``, keep the
values the table already holds.  Afterwards run ``python scripts/validation_page.py``.

Columns: area, case, quantity; reference_value and reference (the value and where it comes
from); measured_value; check and bound (how they are compared: ``rel`` |m / r - 1| <= bound,
``abs`` |m - r| <= bound, ``order`` an observed convergence order m > bound, ``mode`` the
paper's orbit mode, one of its "a/b" names within ours); status (pass, differs, not
settled); tolerance_basis (where the bound comes from); test (the pytest node id that
asserts it); source (how the measured value was obtained); detail.
"""
from __future__ import annotations

import argparse
import csv
import functools
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
for p in (str(ROOT), str(TESTS)):
    if p not in sys.path:
        sys.path.insert(0, p)

TABLE = ROOT / "docs" / "data" / "validation_cases.csv"
REPRODUCTION = ROOT / "docs" / "data" / "reproduction_table.csv"
COLUMNS = ("area", "case", "quantity", "reference_value", "reference", "measured_value", "check", "bound",
           "status", "tolerance_basis", "test", "source", "detail")
AREAS = ("membrane law", "membrane forces", "bending", "BIM identity", "Jeffery", "literature D",
         "rigid [eta]", "time stepping", "paper case")
COMPUTED = "computed by scripts/validation_table.py"
COMPUTED_SLOW = "computed by scripts/validation_table.py --slow"
FROM_REPRODUCTION = "read from docs/data/reproduction_table.csv (long runs of examples/paper/run_set.py)"

THEORY = 'docs/theory.md "Reference values"'
SKALAK = "Skalak et al., Biophys. J. 13, 245 (1973)"
POZRIKIDIS = "Pozrikidis, Boundary Integral and Singularity Methods for Linearized Viscous Flow (CUP 1992)"
BB = "Barthès-Biesel & Rallison, J. Fluid Mech. 113, 251 (1981)"
TAYLOR = "Taylor, Proc. R. Soc. A 146, 501 (1934)"
JEFFERY = "Jeffery, Proc. R. Soc. A 102, 161 (1922)"
EINSTEIN = "Einstein, Ann. Phys. 34, 591 (1911)"
BATCHELOR = "Batchelor & Green, J. Fluid Mech. 56, 401 (1972)"
PAPER = "Zhang & Graham, Phys. Rev. Fluids 5, 023603 (2020), Sec. III"
ROUND_OFF = "float64 round-off"


@dataclass
class Case:
    """One row; ``measure`` returns the measured value (a float)."""
    area: str
    case: str
    quantity: str
    reference_value: float
    reference: str
    check: str
    bound: float
    tolerance_basis: str
    test: str
    measure: Callable[[], float]
    slow: bool = False


def verdict(check: str, reference, measured, bound) -> str:
    """pass / differs for one comparison (the rule of the ``check`` column); an orbit mode is
    judged by examples/paper/report.py's rule, as in the reproduction report."""
    if check == "mode":
        from helpers.examples import PAPER as paper_dir, load_example_module
        if not measured:
            return "not settled"
        agrees = load_example_module(paper_dir / "report.py")._mode_agrees(reference, measured, 0.0)
        return "pass" if agrees == "yes" else "differs"
    m, r, b = float(measured), float(reference), float(bound)
    ok = {"rel": lambda: abs(m / r - 1.0) <= b, "abs": lambda: abs(m - r) <= b, "order": lambda: m > b}[check]()
    return "pass" if ok else "differs"


# ----------------------------------------------------------------------------- membrane laws
def _laws():
    import numpy as np
    from scipy.optimize import brentq

    from capsule_fem.membrane.laws import NeoHookean, Skalak

    def uniaxial_l2(law, l1):
        return brentq(lambda s: law.tensions(l1, s)[1], 0.05, 5.0, xtol=1e-15, rtol=1e-15)

    def area_modulus(law):
        s = np.sqrt(1 + 1e-6)
        return law.tensions(s, s)[0] / 1e-6

    def shear_modulus(law):
        T1, T2 = law.tensions(1 + 1e-6, 1 / (1 + 1e-6))
        return (T1 - T2) / (4e-6)

    f = "tests/test_laws.py::"
    small = "first-order difference at strain 1e-6: error ~1e-6 relative, bound 1e-4"
    return [
        Case("membrane law", "Skalak C = 10, (l1, l2) = (1.2, 1.0)", "T1 / G", 5.808, f"{SKALAK}; {THEORY}",
             "rel", 1e-12, ROUND_OFF, f + "test_skalak_reference_values", lambda: Skalak(10.0).tensions(1.2, 1.0)[0]),
        Case("membrane law", "Skalak C = 10, (l1, l2) = (1.2, 1.0)", "T2 / G", 5.280, f"{SKALAK}; {THEORY}",
             "rel", 1e-12, ROUND_OFF, f + "test_skalak_reference_values", lambda: Skalak(10.0).tensions(1.2, 1.0)[1]),
        Case("membrane law", "Skalak C = 10, uniaxial tension, l1 = 1.3", "l2 where T2 = 0",
             math.sqrt((1 + 10 * 1.3**2) / (1 + 10 * 1.3**4)), "closed form l2^2 = (1 + C l1^2) / (1 + C l1^4)",
             "rel", 1e-12, ROUND_OFF + " (root found to 1e-15)", f + "test_skalak_uniaxial[10.0-1.3]",
             lambda: uniaxial_l2(Skalak(10.0), 1.3)),
        Case("membrane law", "neo-Hookean, uniaxial tension, l1 = 2", "l2 where T2 = 0", 2.0**-0.5,
             "closed form l2 = l1^(-1/2)", "rel", 1e-12, ROUND_OFF + " (root found to 1e-15)",
             f + "test_neo_hookean_uniaxial[2.0]", lambda: uniaxial_l2(NeoHookean(), 2.0)),
        Case("membrane law", "neo-Hookean, equibiaxial l = 1.5", "T / G", 1 - 1.5**-6, "closed form T = 1 - l^(-6)",
             "rel", 1e-12, ROUND_OFF, f + "test_equibiaxial[1.5]", lambda: NeoHookean().tensions(1.5, 1.5)[0]),
        Case("membrane law", "Skalak C = 1", "small-strain area modulus K / G", 3.0, f"K = G (1 + 2C); {THEORY}",
             "rel", 1e-4, small, f + "test_small_strain_moduli[law0-3.0]", lambda: area_modulus(Skalak(1.0))),
        Case("membrane law", "Skalak C = 10", "small-strain area modulus K / G", 21.0, f"K = G (1 + 2C); {THEORY}",
             "rel", 1e-4, small, f + "test_small_strain_moduli[law1-21.0]", lambda: area_modulus(Skalak(10.0))),
        Case("membrane law", "neo-Hookean", "small-strain area modulus K / G", 3.0, f"K = 3 G; {THEORY}",
             "rel", 1e-4, small, f + "test_small_strain_moduli[law2-3.0]", lambda: area_modulus(NeoHookean())),
        Case("membrane law", "Skalak C = 10", "small-strain shear modulus / G", 1.0, f"(T1 - T2) = 2 G (e1 - e2); {THEORY}",
             "rel", 1e-4, small, f + "test_small_strain_moduli[law1-21.0]", lambda: shear_modulus(Skalak(10.0))),
    ]


# ----------------------------------------------------------------------------- membrane forces
def _membrane_forces():
    import numpy as np

    from capsule_fem.membrane.laws import NeoHookean, Skalak, Tension
    from capsule_fem.membrane.membrane import Membrane
    from capsule_fem.mesh.shapes import icosphere, spheroid
    from capsule_fem.mesh.surface import surface_area
    from helpers.finite_differences import minus_energy_gradient
    from test_membrane_shear import random_shape

    def laplace(law):
        # integrated normal load of a sphere inflated by s = 1.1 (lumped weights), level 3
        m = icosphere(3)
        x = 1.1 * m.points
        mem = Membrane(m, law)
        f, a = mem.force_density(x), mem.lumped_areas(x)
        return float(np.sum(np.sum(f * m.points, axis=1) * a) / a.sum())

    def homogeneity(law):
        m = spheroid(2.5, 3)
        return float(np.sum(Membrane(m, law).nodal_forces(1.1 * m.points) * 1.1 * m.points))

    def fd_gradient(law):
        m = spheroid(2.0, 1)
        mem = Membrane(m, law)
        x = random_shape(m, 7)
        F = mem.nodal_forces(x)
        return float(np.abs(F - minus_energy_gradient(mem, x, h=1e-6)).max() / np.abs(F).max())

    f = "tests/test_membrane_shear.py::"
    out = []
    for law, lid in ((Skalak(10.0), "Skalak(C=10)"), (NeoHookean(), "NeoHookean()"), (Tension(1.0), "Tension(tension=1)")):
        out.append(Case("membrane forces", f"{lid}, sphere inflated by 1.1, level 3 (642 nodes)",
                        "mean normal load density (lumped weights)", -2 * law.tensions(1.1, 1.1)[0] / 1.1,
                        "Laplace law f.n = -2 T / R", "rel", 5e-3,
                        "O(h^2) flat-triangle error, observed ~1e-3", f + f"test_inflated_sphere_laplace_law[{lid}]",
                        functools.partial(laplace, law)))
    law = Skalak(10.0)
    out.append(Case("membrane forces", "Skalak(C=10), AR 2.5 spheroid scaled by 1.1, level 3",
                    "sum_i F_i . x_i", -2 * law.tensions(1.1, 1.1)[0] * surface_area(1.1 * spheroid(2.5, 3).points,
                                                                       spheroid(2.5, 3).triangles), "Euler identity of the discrete energy: -2 T A",
                    "rel", 1e-10, ROUND_OFF + " (exact on any mesh)",
                    f + "test_homogeneity_identity[spheroid-3-Skalak(C=10)]", functools.partial(homogeneity, law)))
    out.append(Case("membrane forces", "Skalak(C=10), deformed AR 2 spheroid, level 1", "max |F + dE/dx| / max |F|",
                    0.0, "central differences of the discrete energy, h = 1e-6", "abs", 1e-6,
                    "central-difference truncation ~h^2 and round-off ~1e-10",
                    f + "test_forces_are_minus_energy_gradient[Skalak(C=10)]", functools.partial(fd_gradient, law)))
    return out


# ----------------------------------------------------------------------------- bending
@functools.cache
def _bending_energies(axes, kb):
    """Bending energies (c0 = 0) of icospheres of levels 2-4 stretched by ``axes``."""
    from capsule_fem.membrane.laws import Skalak
    from capsule_fem.membrane.membrane import Membrane
    from capsule_fem.mesh.shapes import icosphere
    from test_bending import LEVELS
    meshes = [icosphere(lv) for lv in LEVELS]
    return [Membrane(m.copy(points=m.points * axes), Skalak(10.0), kb, 0.0).energy(m.points * axes)["bending"]
            for m in meshes]


@functools.cache
def _sphere_c0_loads(kind):
    """(integrated normal load / K_B over levels 2-4, the level-3 pointwise worst |f.n / K_B - 1|)."""
    import numpy as np

    from capsule_fem.mesh.shapes import icosphere
    from test_bending import LEVELS, bending_forces_kind
    kb, integrated, worst = 0.4, [], None
    for lv in LEVELS:
        m = icosphere(lv)
        F, mem = bending_forces_kind(m, kb, 1.0, kind)
        a = mem.lumped_areas(m.points)
        fn = np.sum(F * m.points, axis=1) / a
        integrated.append(float(np.sum(fn * a) / a.sum() / kb))
        if lv == 3:
            worst = float(np.abs(fn / kb - 1).max())
    return integrated, worst


def _bending():
    import numpy as np

    from capsule_fem.membrane.bending import discrete_curvatures
    from capsule_fem.membrane.laws import Skalak
    from capsule_fem.membrane.membrane import Membrane
    from capsule_fem.mesh.shapes import icosphere, spheroid
    from helpers.convergence import observed_order
    from test_bending import H, deform

    def gauss_bonnet():
        m = spheroid(3.0, 4)
        return float(discrete_curvatures(deform(m.points), m.triangles).deficit.sum())

    def mean_curvature():
        m = icosphere(3)
        H_ = Membrane(m, Skalak()).mean_curvature(2.0 * m.points)
        return float(H_[np.argmax(np.abs(H_ + 0.5))])

    e8 = 8 * np.pi * 0.7
    sphere = functools.partial(_bending_energies, (1.0, 1.0, 1.0), 0.7)
    spheroid_e = functools.partial(_bending_energies, (1.0, 1.0, 2.0), 1.0)
    pw, var = functools.partial(_sphere_c0_loads, "pointwise"), functools.partial(_sphere_c0_loads, "variational")
    f = "tests/test_bending.py::"
    willmore = "Willmore energy of a sphere: 8 pi K_B, any radius; " + THEORY
    c0load = "E(R) = 2 pi K_B (R - 2)^2 gives f = +K_B n at R = 1; " + THEORY
    return [
        Case("bending", "deformed AR 3 spheroid, level 4", "sum of angle deficits", 4 * np.pi,
             "Gauss-Bonnet (Descartes): 2 pi chi = 4 pi", "abs", 8 * np.finfo(float).eps * 2 * np.pi * spheroid(3.0, 4).n_points,
             "round-off of N terms of size 2 pi", f + "test_gauss_bonnet_exact[deformed]", gauss_bonnet),
        Case("bending", "sphere R = 2, level 3", "mean curvature H, worst node", -0.5, "H = -1/R (outward normal)",
             "rel", 1e-4, "observed < 3e-5", f + "test_mean_curvature_sign_and_value", mean_curvature),
        Case("bending", "sphere, c0 = 0, K_B = 0.7, level 2 (162 nodes)", "bending energy", e8, willmore,
             "rel", 0.03, "second-order discretisation error at 162 nodes", f + "test_sphere_energy", lambda: sphere()[0]),
        Case("bending", "sphere, c0 = 0, K_B = 0.7, level 3 (642 nodes)", "bending energy", e8, willmore,
             "rel", 0.008, "second-order discretisation error at 642 nodes", f + "test_sphere_energy", lambda: sphere()[1]),
        Case("bending", "sphere, c0 = 0, levels 2-4", "observed order of the energy error", 2.0, willmore,
             "order", 1.9, "observed 1.99", f + "test_sphere_energy",
             lambda: observed_order(H, [abs(e / e8 - 1) for e in sphere()])),
        Case("bending", "spheroid (1, 1, 2), c0 = 0, Richardson of levels 3, 4", "bending energy / K_B", 30.9032, THEORY,
             "rel", 1e-4, "the reference's 6 digits (observed 2e-5)", f + "test_spheroid_energy",
             lambda: spheroid_e()[2] + (spheroid_e()[2] - spheroid_e()[1]) / 3),
        Case("bending", "spheroid (1, 1, 2), c0 = 0, levels 2-4", "observed order of the energy error", 2.0, THEORY,
             "order", 1.9, "observed ~2", f + "test_spheroid_energy",
             lambda: observed_order(H, [abs(e - 30.9032) for e in spheroid_e()])),
        Case("bending", "sphere R = 1, c0 = 1, pointwise load, level 3", "worst |f.n / K_B - 1| over the nodes", 0.0, c0load,
             "abs", 0.02, "observed 1.65 % (Meyer's operator is not pointwise convergent)",
             f + "test_sphere_spontaneous_curvature_normal_force", lambda: pw()[1]),
        Case("bending", "sphere R = 1, c0 = 1, pointwise load, levels 2-4", "observed order of the integrated load error",
             2.0, c0load, "order", 1.9, "observed 1.99", f + "test_sphere_spontaneous_curvature_normal_force",
             lambda: observed_order(H, [abs(v - 1) for v in pw()[0]])),
        Case("bending", "sphere R = 1, c0 = 1, variational load, level 2", "integrated normal load / K_B", 1.0, c0load,
             "rel", 2e-4, "observed 8e-5", f + "test_variational_rest_shape_and_sphere_load", lambda: var()[0][0]),
        Case("bending", "sphere R = 1, c0 = 1, variational load, levels 2-4", "observed order of the integrated load error",
             2.0, c0load, "order", 2.0, "observed errors 8e-5 / 1.5e-5 / 2.3e-6",
             f + "test_variational_rest_shape_and_sphere_load", lambda: observed_order(H, [abs(v - 1) for v in var()[0]])),
    ]


# ----------------------------------------------------------------------------- BIM identities
@functools.cache
def _spheres():
    """{level: (mesh, StokesSolver, mean edge length)} on icospheres 2-4 (test_stokes.spheres)."""
    import numpy as np

    from capsule_fem.mesh.shapes import icosphere
    from capsule_fem.mesh.topology import edge_lengths
    from capsule_fem.stokes.solver import StokesSolver
    from test_stokes import LEVELS
    return {lv: (m, StokesSolver(m), float(np.mean(edge_lengths(m.points, m.triangles))))
            for lv in LEVELS for m in [icosphere(lv)]}


@functools.cache
def _eoc(name, *args):
    """(h, errors) over levels 2-4 for the named sphere identity of tests/test_stokes.py."""
    import numpy as np

    from capsule_fem.stokes import _kernels as bk
    from capsule_fem.stokes.solver import StokesSolver
    from test_stokes import ZERO_FLOW, eoc, reference_sphere_normal_harmonic, weights

    def unit_n(x):
        return x / np.linalg.norm(x, axis=1)[:, None]

    def constant(m, s):
        cols = [s.single_layer(m.points, np.tile(np.eye(3)[k], (m.n_points, 1))) * 8 * np.pi for k in range(3)]
        return np.abs(np.stack(cols, 2) - 16 * np.pi / 3 * np.eye(3)).max() / (16 * np.pi / 3)

    def normal(m, s):
        return np.abs(s.single_layer(m.points, unit_n(m.points)) * 8 * np.pi).max() / (16 * np.pi / 3)

    def harmonic(m, s):
        P, gradP, A, B = reference_sphere_normal_harmonic(args[0])
        n = unit_n(m.points)
        Y = P(n)[:, None]
        exact = A * Y * n + B * (gradP(n) - args[0] * Y * n)
        return np.abs(s.single_layer(m.points, Y * n) * 8 * np.pi - exact).max() / (16 * np.pi / 3)

    def flux(m, s):
        out = np.zeros((m.n_points, 3, 3))
        bk.stresslet_flux(m.points, weights(m)[1], out)
        return np.abs(out + 4 * np.pi * np.eye(3)).max() / (4 * np.pi)

    fields = {"n": unit_n, "toroidal": lambda x: np.stack([x[:, 0] * x[:, 1], x[:, 2] ** 2 - x[:, 0] ** 2,
                                                             -x[:, 1] * x[:, 2]], 1),
              "strain": lambda x: np.stack([x[:, 1], x[:, 0], 0 * x[:, 0]], 1)}
    fields["spheroidal"] = lambda x: 5 * (x[:, 0] * x[:, 1])[:, None] * x - fields["strain"](x)

    def spectrum(m, s):
        q = fields[args[0]](m.points)
        return np.abs(s.double_layer(m.points, q) - args[1] * q).max() / np.abs(q).max()

    def rigid(m, s):
        rng = np.random.default_rng(3)
        q = np.cross(rng.normal(size=3), m.points) + rng.normal(size=3)
        return np.abs(s.double_layer(m.points, q) + q).max() / np.abs(q).max()

    def traction(m, s):
        F = np.array([1.0, 0.3, -0.2])
        u = StokesSolver(m, args[0], flow=ZERO_FLOW, tol=1e-10).velocity(m.points, np.tile(F / (4 * np.pi), (m.n_points, 1)))
        return np.abs(u - F / (6 * np.pi)).max() / np.linalg.norm(F / (6 * np.pi))

    def taylor_rate(m, s):
        k, n = 5.0 / (2 * args[0] + 3), unit_n(m.points)
        u = StokesSolver(m, args[0]).velocity(m.points, np.zeros_like(m.points))
        return np.abs((u * n).sum(1) - k * n[:, 0] * n[:, 1]).max() / (k / 2)

    fn = {"constant": constant, "normal": normal, "harmonic": harmonic, "flux": flux, "spectrum": spectrum,
          "rigid": rigid, "traction": traction, "taylor": taylor_rate}[name]
    return eoc(_spheres(), fn)


def _bim():
    from helpers.convergence import observed_order

    def pair(label, quantity, ref, bound, basis, order_bound, order_basis, test, name, *args):
        """The identity's error at level 4 and its observed order over levels 2-4, as the test asserts."""
        return [Case("BIM identity", f"unit sphere, level 4 (2562 nodes){label}", quantity, 0.0, ref, "abs", bound,
                     basis, "tests/test_stokes.py::" + test, lambda: _eoc(name, *args)[1][-1]),
                Case("BIM identity", f"unit sphere, levels 2-4{label}", "observed order of that error", 2.0, ref,
                     "order", order_bound, order_basis, "tests/test_stokes.py::" + test,
                     lambda: observed_order(*_eoc(name, *args)))]

    out = pair(", load e_k", "max relative error of 8 pi Int G dS against (16 pi / 3) I", f"{POZRIKIDIS}; {THEORY}", 2e-3,
               "measured 1.1e-3", 1.6, "measured 1.9 less a margin", "test_single_layer_of_constant_is_16pi_over_3",
               "constant")
    out += pair(", load n", "max |8 pi Int G . n dS| / (16 pi / 3)", f"Int G . n dS = 0; {POZRIKIDIS}; {THEORY}", 2e-4,
                "measured 1.1e-4", 1.0, "measured 1.3 (pre-asymptotic) less a margin",
                "test_single_layer_of_normal_vanishes", "normal")
    for l in (1, 2, 3):
        out += pair(f", load n Y_{l}", f"max relative error of 8 pi S[n Y_{l}]",
                    "closed form A_l Y n + B_l grad_s Y (Laplace single layers of solid harmonics; tests/test_stokes.py)",
                    1e-3, "measured 5.2e-4 (l = 1) and below", 1.8, "measured 2.05-2.29 less a margin",
                    f"test_single_layer_of_normal_harmonic_load_is_second_order[{l}]", "harmonic", l)
    out += [
        Case("BIM identity", "unit sphere, levels 2-4", "observed order of the bare vertex rule for PV Int T.n dS = -4 pi I",
             1.0, f"{POZRIKIDIS}; {THEORY} (the reason the solver subtracts the singularity)", "order", 0.8,
             "measured 1.0", "tests/test_stokes.py::test_stresslet_flux_is_minus_4pi", lambda: observed_order(*_eoc("flux"))),
        Case("BIM identity", "unit sphere, level 4 (2562 nodes)", "max |D[q] + q| / max |q|, q a rigid motion", 0.0,
             f"rigid motions: eigenvalue -1 of D; {THEORY}", "abs", 1e-12, ROUND_OFF + " (exact with singularity subtraction)",
             "tests/test_stokes.py::test_double_layer_of_constant_and_rigid_motions_is_exact", lambda: _eoc("rigid")[1][-1]),
    ]
    for field, mu, label in (("n", 1.0, "normal field, +1"), ("toroidal", -3 / 5, "degree-2 toroidal, -3/5"),
                             ("strain", -1 / 5, "degree-2 spheroidal, -1/5"), ("spheroidal", 3 / 35, "degree-2 spheroidal, +3/35")):
        out += pair(f", {label}", "max |D[q] - mu q| / max |q|", f"eigenvalue of D on the unit sphere; {THEORY}", 5e-3,
                    "measured 0.9e-3 to 4.3e-3", 1.7, "measured 2.0 less a margin", "test_double_layer_spectrum_on_sphere",
                    "spectrum", field, mu)
    for lam in (0.01, 1.0, 100.0):
        out += pair(f", lambda = {lam:g}, uniform traction", "max |u - U| / |U|",
                    f"U = F / (6 pi mu a) for every lambda; {THEORY}", 3e-3, "measured 2.4e-3 at lambda 0.01, less elsewhere",
                    1.2, "measured 1.4-2.9 by lambda, less ~0.2",
                    f"test_uniform_traction_translates_sphere_at_stokes_velocity[{lam}]", "traction", lam)
    for lam in (0.01, 5.0, 100.0):
        out += pair(f", lambda = {lam:g}, unloaded sphere in shear", "max |u.n - k n_x n_y| / (k / 2)",
                    f"dD/dt = 5 / (2 (2 lambda + 3)) at t = 0; {BB}; {THEORY}", 5e-3, "measured 1.0e-3 to 2.1e-3",
                    1.7, "measured 2.0 less the margin", f"test_unloaded_sphere_in_shear_deforms_at_taylor_rate[{lam}]",
                    "taylor", lam)
    return out


# ----------------------------------------------------------------------------- Jeffery
def _jeffery():
    from helpers.convergence import observed_order
    from test_jeffery_rigid import R, _omega_error

    def ratio(level, psi):
        omega, _, jeffery = _omega_error(level, psi)
        return float(omega[2] / jeffery)

    f = "tests/test_jeffery_rigid.py::"
    rate = f"dpsi/dt = -(r^2 sin^2 psi + cos^2 psi) / (r^2 + 1); {JEFFERY}"
    out = [Case("Jeffery", f"rigid AR {R:g} spheroid (lambda = 1000), axis at psi = {psi:g} deg, level 2",
                "rotation rate / Jeffery's rate", 1.0, rate, "rel", 5e-4, "observed 4.6e-5, x 10",
                f + f"test_viscous_spheroid_turns_at_jefferys_rate[{psi:.1f}]", functools.partial(ratio, 2, psi))
           for psi in (0.0, 90.0)]
    out.append(Case("Jeffery", f"rigid AR {R:g} spheroid, psi = 0, levels 2, 3", "observed order of the rate error",
                    2.0, rate, "order", 2.0, "the double layer's order on the sphere (observed ~3.3)",
                    f + "test_jeffery_rate_error_converges",
                    lambda: observed_order([2.0**-2, 2.0**-3], [abs(ratio(lv, 0.0) - 1) for lv in (2, 3)])))
    out.append(Case("Jeffery", "stiff AR 2 capsule (Skalak, Ca 0.02), level 2", "half period of the tumbling orbit",
                    math.pi * (2.0 + 0.5), f"gammadot T / 2 = pi (r + 1/r); {JEFFERY}", "rel", 0.01,
                    "O(Ca) deformation of the capsule; observed -0.07 %", "tests/test_validation.py::"
                    "test_jeffery_period_stiff_prolate", _jeffery_half_period, slow=True))
    return out


def _jeffery_half_period():
    import numpy as np
    from test_validation import _run
    with tempfile.TemporaryDirectory() as tmp:
        half = np.pi * 2.5
        d = _run(Path(tmp), "jeffery", {"shape": "prolate", "aspect_ratio": 2.0, "mesh_level": 2,
                                        "orientation_deg": [0.0, 90.0]}, {"law": "skalak", "bending_modulus": 0.0},
                 {"capillary_number": 0.02}, {"t_end": half + 1.0, "dt_factor": 0.05})
    ang = np.unwrap(np.radians(d["phi_deg"]), period=np.pi)
    k = np.flatnonzero(ang >= ang[0] + np.pi)[0]
    return float(np.interp(ang[0] + np.pi, ang[k - 1:k + 1], d["t"][k - 1:k + 1]))


# ----------------------------------------------------------------------------- whole runs
@functools.cache
def _sphere_run(law, level, ca, lam, t_end, dt_factor=0.05, max_dt=None, every=0.05):
    """Diagnostics of a spherical capsule run through the real runner (test_validation._run)."""
    from test_validation import _run, _sphere
    time = {"t_end": t_end, **({"dt_factor": dt_factor} if max_dt is None else {"max_dt": max_dt})}
    with tempfile.TemporaryDirectory() as tmp:
        return _run(Path(tmp), "run", _sphere(level), {"law": law, "bending_modulus": 0.0},
                    {"capillary_number": ca, "viscosity_ratio": lam}, time, every=every)


def _tail(key, law, level, ca, lam, t_end, window=0.2):
    from test_validation import _eta, _tail_mean
    d = _sphere_run(law, level, ca, lam, t_end)
    return _eta(d, t_end - window) if key == "eta" else _tail_mean(d, key, t_end - window)


def _literature_d():
    from helpers.convergence import observed_order
    from test_validation import H_LEVELS_2_3, _initial_rate

    def initial_rate(law, lam, level):
        return _initial_rate(_sphere_run(law, level, 0.5, lam, 0.02, max_dt=5e-4, every=0.002))

    f = "tests/test_validation.py::"
    rate_ref = f"dD/dt = 5 / (2 (2 lambda + 3)), a tension-free sphere at t = 0; {BB}; {THEORY}"
    skalak = f"D = (5/4) (2 + 3C) / (1 + 2C) Ca; {BB}; {THEORY}"
    nh = f"D = (25/12) Ca; {BB}; {THEORY}"
    taylor = f"D = Ca (19 lambda + 16) / (16 lambda + 16); {TAYLOR}; {THEORY}"
    out = []
    for level in (2, 3):
        out.append(Case("literature D", f"Skalak C = 10 sphere, lambda = 1, Ca = 0.5, level {level}", "dD/dt at t = 0", 0.5,
                        rate_ref, "rel", 2e-3, "the cubic fit's truncation (observed < 1e-4) x 20",
                        f + "test_initial_deformation_rate[skalak-1.0]",
                        functools.partial(initial_rate, "skalak", 1.0, level)))
    for level, bound in ((2, 3e-2), (3, 8e-3)):
        out.append(Case("literature D", f"neo-Hookean sphere, lambda = 5, Ca = 0.5, level {level}", "dD/dt at t = 0",
                        5 / 26, rate_ref, "rel", bound, "observed error x 1.5 (double-layer quadrature)",
                        f + "test_initial_deformation_rate[neo-hookean-5.0]",
                        functools.partial(initial_rate, "neo-hookean", 5.0, level)))
    out.append(Case("literature D", "neo-Hookean sphere, lambda = 5, levels 2, 3", "observed order of the dD/dt error",
                    2.0, rate_ref, "order", 1.5, "observed order 2.0 less a margin",
                    f + "test_initial_deformation_rate[neo-hookean-5.0]",
                    lambda: observed_order(H_LEVELS_2_3, [abs(initial_rate("neo-hookean", 5.0, lv) / (5 / 26) - 1)
                                                          for lv in (2, 3)])))
    out += [
        Case("literature D", "Skalak C = 10 sphere, lambda = 1, Ca = 0.02, level 2", "steady Taylor deformation D",
             1.25 * 32 / 21 * 0.02, skalak, "rel", 0.05, "the theory's O(Ca) correction (-2.6 % observed) plus a margin",
             f + "test_steady_deformation_skalak_small_ca",
             lambda: _tail("taylor_deformation", "skalak", 2, 0.02, 1.0, 0.7)),
        Case("literature D", "neo-Hookean sphere, lambda = 1, Ca = 0.02, level 2", "steady Taylor deformation D",
             25 / 12 * 0.02, nh, "rel", 0.025, "observed -0.93 % at level 2",
             f + "test_steady_deformation_neo_hookean_small_ca",
             lambda: _tail("taylor_deformation", "neo-hookean", 2, 0.02, 1.0, 0.7)),
        Case("literature D", "drop (tension law), lambda = 1, Ca = 0.05, level 2", "steady Taylor deformation D",
             0.05 * 35 / 32, taylor, "rel", 0.10, "observed +7.8 % at level 2 (order 2.2 towards Taylor)",
             f + "test_drop_taylor_deformation", lambda: _tail("taylor_deformation", "tension", 2, 0.05, 1.0, 1.0)),
    ]
    for law, lam, over_ca, tol, pid, ref in (("skalak", 1.0, 1.25 * 32 / 21, 0.04, "skalak-1.0-1.9047619047619047-0.04", skalak),
                                             ("neo-hookean", 1.0, 25 / 12, 0.015, "neo-hookean-1.0-2.0833333333333335-0.015", nh),
                                             ("skalak", 5.0, 1.25 * 32 / 21, 0.05, "skalak-5.0-1.9047619047619047-0.05", skalak)):
        t_end = 0.7 if lam == 1.0 else 1.6
        name = {"skalak": "Skalak C = 10", "neo-hookean": "neo-Hookean"}[law]
        out.append(Case("literature D", f"{name} sphere, lambda = {lam:g}, Ca = 0.02, level 3",
                        "steady Taylor deformation D", over_ca * 0.02, ref, "rel", tol,
                        "the theory's O(Ca) correction left at level 3, plus a margin",
                        f + f"test_steady_capsule_levels_2_3[{pid}]",
                        functools.partial(_tail, "taylor_deformation", law, 3, 0.02, lam, t_end), slow=True))
    for lam, ca, t_end in ((1.0, 0.05, 1.2), (5.0, 0.02, 1.0)):
        out.append(Case("literature D", f"drop, lambda = {lam:g}, Ca = {ca:g}, level 3", "steady Taylor deformation D",
                        ca * (19 * lam + 16) / (16 * lam + 16), taylor, "rel", 0.025,
                        "observed +1.7 % / +0.9 % at level 3", f + f"test_drop_taylor_levels_2_3[{lam}-{ca}-{t_end}]",
                        functools.partial(_tail, "taylor_deformation", "tension", 3, ca, lam, t_end), slow=True))
    return out


def _rigid_eta():
    f = "tests/test_rheology_per_flow.py::"
    einstein = f"[eta] = 5/2 for rigid spheres; {EINSTEIN}"
    extensional = f"Sigma = 5 E for rigid spheres; {BATCHELOR}"
    basis = "level-2 error 0.54 % + elastic transient 0.6 %, with a margin"
    out = [
        Case("rigid [eta]", "Skalak C = 10 sphere, Ca = 0.005 (nearly rigid), level 2", "[eta], mean over t in [0.15, 0.25]",
             2.5, einstein + "; " + THEORY, "rel", 0.01, "twice the larger observed error (levels 2, 3)",
             "tests/test_validation.py::test_intrinsic_viscosity_of_rigid_like_sphere",
             lambda: _tail("eta", "skalak", 2, 0.005, 1.0, 0.25, window=0.1)),
        Case("rigid [eta]", "Skalak C = 10 sphere, Ca = 0.01, simple shear, level 2", "[eta] at t = 20 Ca", 2.5, einstein,
             "rel", 0.015, basis, f + "test_simple_shear_keys_unchanged_and_rigid_limit",
             functools.partial(_stiff_sphere_final, "simple-shear", "intrinsic_viscosity")),
        Case("rigid [eta]", "Skalak C = 10 sphere, Ca = 0.01, planar extension, level 2",
             "[eta_P] = Sigma_xx - Sigma_yy at t = 20 Ca", 10.0, extensional, "rel", 0.015, basis,
             f + "test_planar_extension_summary_reports_the_extensional_viscosities",
             functools.partial(_stiff_sphere_final, "planar-extension", "intrinsic_extensional_viscosity")),
        Case("rigid [eta]", "Skalak C = 10 sphere, Ca = 0.01, planar extension, level 2",
             "[eta_P2] = Sigma_zz - Sigma_yy at t = 20 Ca", 5.0, extensional, "rel", 0.05,
             "its O(Ca) term (-2.8 % at Ca 0.01) + transient 0.9 %, with a margin",
             f + "test_planar_extension_summary_reports_the_extensional_viscosities",
             functools.partial(_stiff_sphere_final, "planar-extension", "intrinsic_second_extensional_viscosity")),
    ]
    for lam, ca, t_end, value in ((1.0, 0.05, 1.2, 1.75), (5.0, 0.02, 1.0, 27 / 12)):
        out.append(Case("rigid [eta]", f"drop, lambda = {lam:g}, Ca = {ca:g}, level 3", "[eta]", value,
                        f"[eta] = (5 lambda + 2) / (2 (lambda + 1)); Taylor, Proc. R. Soc. A 138, 41 (1932); {THEORY}",
                        "rel", 0.025, "observed +1.95 % / +1.7 % at level 3",
                        f"tests/test_validation.py::test_drop_taylor_levels_2_3[{lam}-{ca}-{t_end}]",
                        functools.partial(_tail, "eta", "tension", 3, ca, lam, t_end), slow=True))
    return out


@functools.cache
def _stiff_sphere_final(kind, key):
    """summary.json's final value of ``key`` for the stiff sphere of tests/test_rheology_per_flow.py."""
    return float(_stiff_sphere_summary(kind)["final"][key])


@functools.cache
def _stiff_sphere_summary(kind):
    from test_rheology_per_flow import _stiff_sphere

    with tempfile.TemporaryDirectory() as tmp:   # mktemp: what _stiff_sphere uses of pytest's tmp_path_factory
        factory = SimpleNamespace(mktemp=lambda name: Path(tmp, name).mkdir() or Path(tmp, name))
        return _stiff_sphere(factory, kind)[1]


# ----------------------------------------------------------------------------- time stepping
def _time_stepping():
    from helpers.convergence import observed_order
    from test_dynamics import HS, _integrate, _naive_ab2_error
    from capsule_fem.stepping.integrators import AB2, RK2

    f = "tests/test_dynamics.py::"
    ode = "x' = (1 + 0.5 cos t) J x (exact: rotation by t + 0.5 sin t), step ratios jumping between 1/2 and 2"
    basis = "a three-point fit's pre-asymptotic slope: +-0.25"
    return [
        Case("time stepping", "AB2, variable-step weights", "observed order", 2.0, ode, "abs", 0.25, basis,
             f + "test_ab2_variable_step_is_second_order", lambda: observed_order(HS, [_integrate(AB2(), h) for h in HS])),
        Case("time stepping", "AB2 with constant-step weights on variable steps", "observed order", 1.0, ode, "abs",
             0.25, basis + " (the mistake the variable-step weights avoid)",
             f + "test_naive_ab2_weights_lose_an_order_on_variable_steps",
             lambda: observed_order(HS, [_naive_ab2_error(h) for h in HS])),
        Case("time stepping", "RK2 (Heun)", "observed order", 2.0, ode, "abs", 0.25, basis,
             f + "test_rk2_is_second_order", lambda: observed_order(HS, [_integrate(RK2(), h) for h in HS])),
    ]


# ----------------------------------------------------------------------------- the paper's cases
def _paper_rows() -> list[dict]:
    with open(REPRODUCTION, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["model"] == "face value"]
    out = []
    for r in rows:
        settled = r["status"] == "settled"
        theta = (f"{float(r['theta_bar_eq']):.1f} ± {float(r['theta_bar_eq_err']):.1f} deg"
                 if settled else f"no plateau by t = {float(r['t_end']):g}")
        nodes = 10 * 4 ** int(r["mesh_level"]) + 2      # the icosphere of that level
        out.append({
            "area": "paper case", "case": f"{r['case']} ({nodes} nodes)", "quantity": "orbit mode",
            "reference_value": r["paper_mode"], "reference": PAPER,
            "measured_value": r["mode"] if settled else "", "check": "mode", "bound": "",
            "status": verdict("mode", r["paper_mode"], r["mode"] if settled else "", ""),
            "tolerance_basis": "the mode names of the paper (an 'a/b' pair: either)",
            "test": "tests/test_paper_examples.py::test_reproduction_table_agreement_count_is_the_reports",
            "source": FROM_REPRODUCTION,
            "detail": f"theta_bar_eq {theta}; paper: {r['paper_theta_bar_eq']}"})
    return out


CASE_GROUPS = (_laws, _membrane_forces, _bending, _bim, _jeffery, _literature_d, _rigid_eta, _time_stepping)


def all_cases() -> list[Case]:
    return [c for group in CASE_GROUPS for c in group()]


def measure(case: Case) -> dict:
    m = float(case.measure())
    return {"area": case.area, "case": case.case, "quantity": case.quantity, "reference_value": repr(float(case.reference_value)),
            "reference": case.reference, "measured_value": repr(m), "check": case.check, "bound": repr(float(case.bound)),
            "status": verdict(case.check, case.reference_value, m, case.bound), "tolerance_basis": case.tolerance_basis,
            "test": case.test, "source": COMPUTED_SLOW if case.slow else COMPUTED, "detail": ""}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slow", action="store_true", help="also measure the cases of `make validate` (long runs)")
    ap.add_argument("--only", action="append", choices=AREAS, help="re-measure only this area (repeatable)")
    args = ap.parse_args(argv)
    old = {}
    if TABLE.is_file():
        with open(TABLE, newline="") as fh:
            old = {(r["area"], r["case"], r["quantity"]): r for r in csv.DictReader(fh)}
    rows = []
    for case in all_cases():
        k = (case.area, case.case, case.quantity)
        if (args.only and case.area not in args.only) or (case.slow and not args.slow):
            if k in old:
                rows.append(old[k])
            continue
        row = measure(case)
        print(f"{row['status']:8s} {case.area}: {case.case}: {case.quantity} = {float(row['measured_value']):.6g}", flush=True)
        rows.append(row)
    rows += _paper_rows()
    TABLE.parent.mkdir(parents=True, exist_ok=True)
    with open(TABLE, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {TABLE.relative_to(ROOT)}: {len(rows)} rows; now run python scripts/validation_page.py")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
