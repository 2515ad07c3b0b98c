"""Scene files: a TOML description of one simulation, validated into typed objects.

A scene has five sections, ``[capsule]``, ``[membrane]``, ``[flow]``, ``[time]`` and
``[output]``; every key has a default, so an empty file is a valid scene (the paper's
AR = 2 prolate capsule, kB = 0.02, lambda = 1, Ca = 0.2).  Each key is documented once,
by the ``description`` (meaning and units) and ``json_schema_extra["allowed"]`` (the
values accepted) of its field below; docs/guide/scene-keys.md is the table generated
from them by scripts/scene_keys.py (tests/test_docs.py checks it is up to date).
Unknown keys, wrong types and out-of-range values raise :class:`SceneError`,
whose message names the key (``section.key``) and what is allowed.  Nothing is
written to disk while loading, so bad input stops a run before any output.

Accuracy presets (an optional top-level key, before the first section)::

    accuracy = "paper"           # "draft" | "paper" | "converged"; absent = the defaults above

A preset only changes the defaults of the keys it names (ACCURACY_PRESETS); a key
given explicitly in the file (or by ``--set``) wins over the preset.  The resolved
scene written by :func:`scene_to_toml` keeps the preset's name and the resolved
values, so a resumed run reproduces it.  The values come from the speed-accuracy map
of docs/reports/performance.md, section 5 (benchmarks/accuracy.py), and section 7
(benchmarks/error_control.py).  Each preset is an error-controlled one (``time.tolerance``,
capsule_fem.stepping.control; the stability caps dt_factor 0.08 and bending_dt_factor 0.4
then apply unless given):

    draft      mesh_level 2, tolerance 1e-5  (3.6-3.9x fewer steps than dt_factor 0.02;
                                              time errors 1.9-17x the fixed rule's, at most
                                              2.8e-3 of the level-2 spatial error)
    paper      mesh_level 2, tolerance 1e-6  (the paper's resolution and total error; time
                                              errors 0.70x / 1.13x / 19x those of its fixed
                                              rule dt = 0.02 Ca l_min on the cases (a) / (c) /
                                              (b) of section 7, with 2.7x / 3.1x / 1.8x fewer
                                              steps; at most 3.5e-4 of the spatial error)
    converged  mesh_level 3, tolerance 1e-6

With ``time.scheme = "ab3"`` (SCHEME_PRESETS, :func:`preset_defaults`) draft is tolerance 1e-4,
paper and converged 1e-5: third order reaches those accuracies at looser tolerances (its time
errors there are 0.27-0.47x and 0.08-0.22x the fixed rule's on the same cases; at level 3,
1e-5 gives the results of 1e-6; section 14).  With ``time.scheme = "abm4"`` draft is 1e-3,
paper 1e-4 and converged 1e-5 (its time errors at 1e-4 are 0.006-0.03x the fixed rule's on
those cases, with 3.25-3.29x fewer velocity evaluations; section 18).

Every preset also sets ``output.interpolate_diagnostics = true`` (records from the steps'
dense output instead of steps landed on them; 16.5 % fewer steps on the paper's heaviest case,
section 15), except in a scene whose own ``time.tolerance`` is 0.

Before 0.2 the presets were fixed rules (draft: dt_factor 0.05, paper and converged: 0.02);
``time.tolerance = 0`` with ``time.dt_factor`` given restores a fixed rule under any preset.
The paper's example scenes (examples/paper/) name no preset and keep its fixed rule.

A mesh file named in ``capsule.shape`` is resolved relative to the scene file's
directory and checked with :func:`capsule_fem.mesh.files.load_mesh` during
validation; the resolved scene stores its absolute path.

Upper bounds (bad input): values far outside anything the model can run
are refused rather than left to fail hours later -- aspect_ratio <= 20,
capillary_number <= 1e3, viscosity_ratio <= 1e4, skalak_C <= 1e4,
bending_modulus <= 1e3, |spontaneous_curvature| <= 1e3, mesh_regularization <= 1e3,
t_end <= 1e6, dt_factor and bending_dt_factor <= 1e3, and at most 1e7 diagnostics
records, 1e5 VTK frames and 1e6 checkpoints per run (t_end / *_every).  Angles are
in degrees and must lie in [-360, 360]: radians cannot be told from small angles in
degrees, so they are not guessed at; a key ``*_rad`` is refused with a pointer to
its ``*_deg`` spelling.  Every message is one line.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, ClassVar, Literal, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_serializer,
    model_validator,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["SceneError", "Scene", "CapsuleSection", "MembraneSection", "FlowSection",
           "TimeSection", "OutputSection", "load_scene", "parse_scene", "scene_to_toml",
           "scene_to_dict", "scene_from_toml", "apply_overrides", "SHAPES", "LAWS", "FLOWS", "SCHEMES",
           "ACCURACY_PRESETS", "SCHEME_PRESETS", "preset_defaults", "RESUMABLE_CHANGES", "scene_differences", "os_error_reason"]

SHAPES = ("sphere", "prolate", "oblate")
LAWS = ("skalak", "neo-hookean", "tension")
FLOWS = ("simple-shear", "planar-extension")
SCHEMES = ("ab2", "ab3", "abm4", "rk2")

# accuracy = "..." (top-level key): the defaults each preset sets, {section: {key: value}};
# chosen from the measured speed-accuracy map (docs/reports/performance.md, section 5) and
# the error-control measurements (section 7: with "paper"'s tolerance 1e-6 the total errors
# of the speed-accuracy cases are those of the fixed rule dt_factor 0.02 to 3 digits)
# the error-controlled presets also take the diagnostics records from the steps that pass
# them (output.interpolate_diagnostics) instead of landing steps on them: on the paper's
# heaviest case landing took 94,234 steps against 78,665 (docs/reports/performance.md section
# 15); a scene that sets time.tolerance = 0 keeps the landing
ACCURACY_PRESETS = {
    "draft": {"capsule": {"mesh_level": 2}, "time": {"tolerance": 1e-5},
              "output": {"interpolate_diagnostics": True}},
    "paper": {"capsule": {"mesh_level": 2}, "time": {"tolerance": 1e-6},
              "output": {"interpolate_diagnostics": True}},
    "converged": {"capsule": {"mesh_level": 3}, "time": {"tolerance": 1e-6},
                  "output": {"interpolate_diagnostics": True}},
}
# what a preset sets instead for a scene of another time-stepping scheme, {scheme: {preset:
# {section: {key: value}}}} over ACCURACY_PRESETS (preset_defaults).  AB3's error per unit
# time falls as h^3, so it reaches a preset's accuracy at a looser tolerance: on the
# speed-accuracy cases its time errors at 1e-4 are 0.27-0.47x, at 1e-5 0.08-0.22x those of
# the fixed rule dt_factor 0.02, and on the paper's heaviest case both stay within 0.8 of
# every error bar of the fixed rule; at level 3 ("converged") 1e-5 gives AB3's 1e-6 results
# to 0.001 of their error bars, in 1.13x fewer steps (docs/reports/performance.md section 14)
# ABM4 (fourth order, error per unit time ~ h^4): at 1e-4 its time errors on the
# speed-accuracy cases are 0.006-0.03x the fixed rule's, and on the paper's heaviest case
# every result is within 0.26 of the fixed rule's error bars, with the caps setting 84 % of
# the steps; at 1e-3 the caps set all of them (docs/reports/performance.md section 18).
# "converged" (level 3) keeps a tenfold margin, as AB3's does
SCHEME_PRESETS = {"ab3": {"draft": {"time": {"tolerance": 1e-4}},
                          "paper": {"time": {"tolerance": 1e-5}},
                          "converged": {"time": {"tolerance": 1e-5}}},
                  "abm4": {"draft": {"time": {"tolerance": 1e-3}},
                           "paper": {"time": {"tolerance": 1e-4}},
                           "converged": {"time": {"tolerance": 1e-5}}}}
ACCURACY_KEY = "accuracy"
# the message for a TOML text nested deeper than the reader (tomllib recurses) can go
TOO_DEEP = "arrays or inline tables nested too deeply"


class SceneError(ValueError):
    """A scene file or override is invalid; the message names the key and what is allowed."""


class _Section(BaseModel):
    # strict: TOML already carries types, so "0.2" (a string) or 1 (for a bool) is an
    # error rather than silently coerced; integers are still accepted for floats.
    model_config = ConfigDict(extra="forbid", validate_assignment=True, strict=True)
    # keys added after 0.1 that are left out of the dump while they hold their defaults, so
    # the resolved TOML of a scene that does not use them -- in scene.toml, the checkpoint,
    # diagnostics.h5 and a sweep's run identity -- is the text it was before they existed
    LEFT_OUT_AT_DEFAULT: ClassVar[tuple[str, ...]] = ()

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        d = handler(self)
        if isinstance(d, dict):
            for key in self.LEFT_OUT_AT_DEFAULT:
                if getattr(self, key) == type(self).model_fields[key].default:
                    d.pop(key, None)
        return d


def _finite(v: float, what: str) -> float:
    if not math.isfinite(v):
        raise ValueError(f"must be a finite number ({what})")
    return v


def _e(x: float) -> str:
    """1000.0 -> "1e3" (the spelling of the bounds in the docs and messages)."""
    m, e = f"{x:.0e}".split("e")
    return f"{m}e{int(e)}"


def _at_most(v: float, hi: float, what: str) -> float:
    if v > hi:
        raise ValueError(f"must be {what}, got {v:g} (larger than {_e(hi)})")
    return v


def _positive(v: float, hi: float | None = None, note: str = "") -> float:
    """A finite number > 0 (and <= hi when given), or ValueError saying which rule failed."""
    _finite(v, "> 0")
    if v <= 0:
        raise ValueError(f"must be > 0{note}, got {v}")
    return v if hi is None else _at_most(v, hi, f"in (0, {_e(hi)}]")


def _non_negative(v: float, hi: float | None = None, note: str = "") -> float:
    """A finite number >= 0 (and <= hi when given), or ValueError saying which rule failed."""
    _finite(v, ">= 0")
    if v < 0:
        raise ValueError(f"must be >= 0{note}, got {v}")
    return v if hi is None else _at_most(v, hi, f"in [0, {_e(hi)}]")


# records per run above which a scene is refused (output intervals far too small)
MAX_RECORDS = {"diagnostics_every": 1e7, "vtk_every": 1e5, "checkpoint_every": 1e6}


class CapsuleSection(_Section):
    LEFT_OUT_AT_DEFAULT = ("mesh_mapping", "mesh_axis_through")

    shape: str = Field(
        "prolate",
        description="Rest shape: a sphere, a prolate or an oblate spheroid (see aspect_ratio), or the "
                    "path of a closed, consistently oriented triangle surface in any format meshio "
                    "reads (relative to the scene file's folder; checked when the scene is loaded). "
                    "Spheroids have the volume of the unit sphere (a = 1).",
        json_schema_extra={"allowed": '"sphere" | "prolate" | "oblate" | path to a mesh file'})
    aspect_ratio: float = Field(
        2.0,
        description="AR = a1 / a2, the major over the minor semi-axis of the spheroid "
                    "(dimensionless); ignored for \"sphere\" and mesh files.",
        json_schema_extra={"allowed": "a finite number in [1, 20]"})
    mesh_level: int = Field(
        2,
        description="Times the icosahedron is subdivided: 2 gives 162 nodes and 320 triangles (the "
                    "paper's mesh), 3 gives 642 nodes, 4 gives 2562; ignored for mesh files.",
        json_schema_extra={"allowed": "an integer 0..5"})
    # the node distribution of the spheroid (capsule_fem.mesh.shapes); the defaults are the
    # historic mesh, and are left out of the dump (_dump) so its resolved scenes keep their text
    mesh_mapping: Literal["scaled", "projected", "area-equalised"] = Field(
        "scaled",
        description="How the unit icosphere is put onto the spheroid: \"scaled\", each coordinate "
                    "times its semi-axis (the largest triangles at the equator of a prolate, near "
                    "the poles of an oblate; max/min area 2.4 at AR 2, level 2); \"projected\", "
                    "each node moved along its ray from the centre onto the spheroid (the reverse, "
                    "max/min 4.4); \"area-equalised\", the scaled mesh relaxed along the spheroid "
                    "until the triangle areas are as equal as the connectivity allows (max/min "
                    "1.12). On a sphere only \"area-equalised\" changes the mesh; not for mesh "
                    "files.")
    mesh_axis_through: Literal["edge-midpoint", "vertex", "face-centre"] = Field(
        "edge-midpoint",
        description="Which feature of the icosahedron lies on the symmetry axis (at both poles): "
                    "the midpoint of an edge (a 2-fold site; a 6-valent node from mesh_level 1), "
                    "a 5-valent vertex (5-fold) or the centre of a triangle (3-fold); set by "
                    "turning the icosphere before it is mapped. On a sphere it only turns the mesh "
                    "(the feature then lies along orientation_deg); not for mesh files.")
    orientation_deg: list[float] = Field(
        [90.0, 5.0],
        description="Initial direction [phi0, theta0] of the long (symmetry) axis, in degrees: "
                    "theta0 from the vorticity axis z, phi0 from y towards x (Jeffery's angles). "
                    "[90, alpha] puts the axis in the flow-vorticity plane at alpha from the "
                    "vorticity axis.",
        json_schema_extra={"allowed": "[phi0, theta0] in degrees, each in [-360, 360]"})
    mesh_regularization: float = Field(
        1.0,
        description="Drops (law = \"tension\") only: rate, in units of the shear rate, of the "
                    "tangential velocity that keeps the mesh regular; 0 moves the nodes with the "
                    "normal velocity alone.",
        json_schema_extra={"allowed": "a finite number in [0, 1e3]"})

    @field_validator("shape")
    @classmethod
    def _shape(cls, v: str, info: ValidationInfo) -> str:
        if v in SHAPES:
            return v
        from capsule_fem.mesh.files import load_mesh
        from capsule_fem.mesh.validation import MeshError
        base = Path((info.context or {}).get("base_dir", "."))
        try:  # "~nosuchuser/m.vtu" raises RuntimeError, a name longer than the OS allows OSError
            p = Path(v).expanduser()
            if not p.is_absolute():
                p = base / p
            found = p.is_file()
        except (OSError, RuntimeError) as exc:
            raise ValueError(f'must be "sphere", "prolate", "oblate" or the path of a mesh file; '
                             f'{_short(v)} cannot be a path ({os_error_reason(exc)})') from None
        if not found:
            raise ValueError(f'must be "sphere", "prolate", "oblate" or the path of a mesh file; '
                             f'{v!r} is none of these (no file {p})')
        try:
            load_mesh(p)
        except MeshError as exc:
            raise ValueError(f"mesh file fails validation: {exc}") from None
        return str(p.resolve())

    @field_validator("aspect_ratio")
    @classmethod
    def _ar(cls, v: float) -> float:
        _finite(v, "aspect ratio >= 1")
        if v < 1.0:
            raise ValueError(f"must be >= 1 (major / minor semi-axis), got {v}")
        return _at_most(v, 20.0, "<= 20 (the mapped icosphere mesh degenerates beyond)")

    @field_validator("mesh_level")
    @classmethod
    def _level(cls, v: int) -> int:
        if not 0 <= v <= 5:
            raise ValueError(f"must be an integer in 0..5 (2 -> 162 nodes, 3 -> 642, 4 -> 2562), got {v}")
        return v

    @field_validator("mesh_mapping", "mesh_axis_through")
    @classmethod
    def _mesh_variant(cls, v: str, info: ValidationInfo) -> str:
        shape = info.data.get("shape")  # absent when the shape itself failed validation
        default = cls.model_fields[info.field_name].default
        if shape is not None and shape not in SHAPES and v != default:
            raise ValueError(f'applies to "sphere", "prolate" and "oblate" only: a mesh file '
                             f'(capsule.shape) is used as it is; allowed with a mesh file: "{default}"')
        return v

    @field_validator("orientation_deg")
    @classmethod
    def _orient(cls, v):
        if len(v) != 2:
            raise ValueError(f"must be two angles [phi0, theta0] in degrees, got {len(v)} values")
        for a in v:
            _finite(a, "[phi0, theta0] in degrees")
            if abs(a) > 360.0:
                raise ValueError(f"angles are in degrees and must lie in [-360, 360], got {a:g}")
        return v

    @field_validator("mesh_regularization")
    @classmethod
    def _reg(cls, v: float) -> float:
        return _non_negative(v, 1e3)


class MembraneSection(_Section):
    LEFT_OUT_AT_DEFAULT = ("spontaneous_curvature_laplacian", "mean_curvature_convention")

    law: Literal["skalak", "neo-hookean", "tension"] = Field(
        "skalak",
        description="In-plane law of the membrane: Skalak (shear and area resistance, area "
                    "modulus G (1 + 2C)), neo-Hookean (area modulus 3G) or a constant isotropic "
                    "tension (a drop: no shear resistance, Ca built on the tension).")
    skalak_C: float = Field(
        10.0,
        description="Skalak's area-dilatation parameter C (dimensionless): the area modulus is "
                    "K = G (1 + 2C); used by the Skalak law only.",
        json_schema_extra={"allowed": "a finite number in (0, 1e4]"})
    bending_modulus: float = Field(
        0.02,
        description="Helfrich bending modulus kB = K_B / (a^2 G) (dimensionless); 0 switches "
                    "bending off.",
        json_schema_extra={"allowed": "a finite number in [0, 1e3]"})
    spontaneous_curvature: Union[Literal["rest", "rest-analytic"], float] = Field(
        "rest",
        description="Spontaneous curvature c0 = -2 H0, in units of 1/a: \"rest\" gives every "
                    "material point the curvature of the rest shape (which is then free of "
                    "bending load); a number sets one c0 everywhere (0: a flat spontaneous shape). "
                    "\"rest\" takes -2H of the discrete rest mesh; \"rest-analytic\" takes -2H "
                    "of the exact sphere or spheroid at each rest node (2 everywhere on the unit "
                    "sphere), so the rest mesh carries the load of the mesh curvature's "
                    "discretisation error (its bending energy vanishes with refinement, its "
                    "pointwise load does not); it cannot be used with a mesh file shape.",
        json_schema_extra={"allowed": '"rest-analytic" (sphere, prolate, oblate), "rest" or a '
                                      'number in [-1e3, 1e3]'})
    # the discrete bending load of capsule_fem.membrane.bending.Helfrich; why "balanced" is
    # the default: docs/reports/reproduction.md
    bending_force: Literal["balanced", "pointwise", "variational"] = Field(
        "balanced",
        description="Discrete bending load: \"balanced\", the pointwise Laplace-Beltrami load "
                    "with its spurious net force and torque removed; \"pointwise\", that load as "
                    "it is; \"variational\", the exact gradient of the discrete bending energy.")
    # capsule_fem.membrane.bending (module docstring): the two shape equations
    spontaneous_curvature_laplacian: Literal["kept", "dropped"] = Field(
        "kept",
        description="The Laplacian term of the bending load -kB [Laplace-Beltrami(2H + c0) + "
                    "(2H + c0)(2H^2 - 2K - c0 H)] n: \"kept\", the Laplace-Beltrami acts on "
                    "2H + c0 (the exact first variation of the bending energy when c0 varies over "
                    "the surface, a material field); \"dropped\", on 2H alone (the shape "
                    "equation derived for a uniform c0, the term kB Laplace-Beltrami(c0) n "
                    "dropped: with c0 = \"rest\" on a non-spherical rest shape the rest shape "
                    "then carries a bending prestress). The same load when c0 is uniform. For "
                    "bending_force \"balanced\" and \"pointwise\" only (\"variational\" is "
                    "the exact gradient of the discrete energy: \"dropped\" is refused with it).",
        json_schema_extra={"allowed": '"kept" | "dropped" (not with bending_force = "variational")'})

    # how the paper's kappa_H is read (docs/theory.md "Helfrich bending and the discrete
    # Laplace-Beltrami operator"; why the key exists: docs/reports/reproduction.md)
    mean_curvature_convention: Literal["half-sum", "sum"] = Field(
        "half-sum",
        description="What kappa_H in the bending energy (K_B / 2) Int (2 kappa_H + c0)^2 dS "
                    "stands for: \"half-sum\", the mean curvature (k1 + k2) / 2 (the paper's "
                    "words at face value); \"sum\", the sum k1 + k2 (the length of Meyer et "
                    "al.'s mean-curvature normal, Laplace-Beltrami(x) = (k1 + k2) n, taken as "
                    "kappa_H). With \"sum\" the bending energy and load are 4 times those of "
                    "\"half-sum\" at the same bending_modulus (and a numeric "
                    "spontaneous_curvature is read in the same convention, i.e. halved); the "
                    "bending time-step cap follows the effective modulus 4 kB.",
        json_schema_extra={"allowed": '"half-sum" | "sum"'})

    @property
    def bending_scale(self) -> float:
        """Effective over given bending modulus: 4 under the "sum" convention, else 1."""
        return 4.0 if self.mean_curvature_convention == "sum" else 1.0

    @field_validator("skalak_C")
    @classmethod
    def _c(cls, v: float) -> float:
        return _positive(v, 1e4)

    @field_validator("bending_modulus")
    @classmethod
    def _kb(cls, v: float) -> float:
        return _non_negative(v, 1e3, " (0 switches bending off)")

    @field_validator("spontaneous_curvature")
    @classmethod
    def _c0(cls, v):
        if isinstance(v, float):
            _finite(v, '"rest", "rest-analytic" or a number')
            if abs(v) > 1e3:
                raise ValueError(f'must be "rest", "rest-analytic" or a number in [-1e3, 1e3], got {v:g}')
        return v

    @field_validator("spontaneous_curvature_laplacian")
    @classmethod
    def _c0_laplacian(cls, v: str, info: ValidationInfo) -> str:
        force = info.data.get("bending_force", "balanced")
        if v == "dropped" and force == "variational":
            raise ValueError('"dropped" needs bending_force = "balanced" or "pointwise", got '
                             'bending_force = "variational" (the exact gradient of the discrete '
                             'energy, which has no Laplacian term to drop)')
        return v


class FlowSection(_Section):
    LEFT_OUT_AT_DEFAULT = ("single_layer_rule", "formulation")

    kind: Literal["simple-shear", "planar-extension"] = Field(
        "simple-shear",
        description="Undisturbed flow, in units of its rate: simple shear u = (y, 0, 0) (x flow, "
                    "y gradient, z vorticity) or planar extension u = (x, -y, 0).")
    capillary_number: float = Field(
        0.2,
        description="Capillary number Ca = mu gammadot a / G, viscous over elastic stress "
                    "(for a drop, mu gammadot a / sigma with sigma the tension).",
        json_schema_extra={"allowed": "a finite number in (0, 1e3]"})
    viscosity_ratio: float = Field(
        1.0,
        description="Viscosity ratio lambda of the inner to the outer fluid; 1 needs the single "
                    "layer only, any other value adds the double layer (solved by GMRES).",
        json_schema_extra={"allowed": "a finite number in (0, 1e4]"})
    # the quadrature of the single layer (capsule_fem.stokes.solver, StokesSolver's
    # single_layer_rule); the default is the historic rule, left out of the dump (_dump)
    single_layer_rule: Literal["vertex", "strain-subtraction"] = Field(
        "vertex",
        description="Quadrature of the single layer: \"vertex\", the far-field vertex rule with "
                    "the normal-load subtraction (the normal part of the load second order, the "
                    "tangential part first order); \"strain-subtraction\", each node also "
                    "subtracts the tangential part of its load as the traction of a linear "
                    "strain flow, whose single layer is its double layer (reciprocal identity), "
                    "so the tangential part converges at second order too (about 1.5-2x the "
                    "single layer's cost).")
    # capsule_fem.stokes.single_layer_density (module docstring); left out of the dump while
    # "direct" (_dump), so the resolved scenes of existing runs keep their text
    formulation: Literal["direct", "single-layer-density"] = Field(
        "direct",
        description="Boundary-integral equation solved when viscosity_ratio is not 1: \"direct\" "
                    "(the default), the second-kind equation for the membrane velocity, u - kappa "
                    "D[u] = 2 u_inf / (1 + lambda) + S[f] / (4 pi (1 + lambda)), kappa = (1 - "
                    "lambda)/(1 + lambda); \"single-layer-density\", the paper's (Zhang & Graham "
                    "2020, Sec. II.B): u = u_inf + S[q] with the single-layer density q of q - "
                    "kappa D'[q] = f / (4 pi (1 + lambda)) + kappa f_inf / (4 pi), D' the adjoint "
                    "double layer and f_inf the traction of the undisturbed flow (less accurate "
                    "for large lambda: the O(1) density's single-layer error does not shrink "
                    "with the O(1/lambda) deformation rate). The same single layer at lambda = 1.")

    @field_validator("capillary_number", "viscosity_ratio")
    @classmethod
    def _pos(cls, v: float, info: ValidationInfo) -> float:
        return _positive(v, 1e3 if info.field_name == "capillary_number" else 1e4)


def _positive_tolerance(data: Any) -> bool:
    """A time table whose tolerance is a number > 0 (error-controlled stepping)."""
    return (isinstance(data, dict) and isinstance(data.get("tolerance"), (int, float))
            and not isinstance(data.get("tolerance"), bool) and data["tolerance"] > 0)


class TimeSection(_Section):
    LEFT_OUT_AT_DEFAULT = ("tolerance",)

    t_end: float = Field(
        200.0,
        description="Simulated time at which the run ends, in units of 1/gammadot (strain units).",
        json_schema_extra={"allowed": "a finite number in (0, 1e6]"})
    dt_factor: float = Field(
        0.02,
        description="Time step factor: dt = dt_factor Ca l_min, with l_min the shortest edge "
                    "of the current mesh (in units of a); 0.02 is the paper's value.",
        json_schema_extra={"allowed": "a finite number in (0, 1e3]"})
    scheme: Literal["ab2", "ab3", "abm4", "rk2"] = Field(
        "ab2",
        description="Time integrator: \"ab2\", variable-step second-order Adams-Bashforth (one "
                    "velocity evaluation per step); \"ab3\", third order (one evaluation, "
                    "longer steps at a given accuracy, smaller stability caps); \"abm4\", the "
                    "fourth-order Adams-Bashforth-Moulton predictor-corrector (two evaluations, "
                    "a stability interval 1.93x AB2's); "
                    "\"rk2\", Heun's method (two).")
    bending_dt_factor: float = Field(
        0.2,
        description="Cap from the bending stiffness: dt <= bending_dt_factor Ca l_min^3 / kB "
                    "(no cap when kB = 0).",
        json_schema_extra={"allowed": "a finite number in (0, 1e3]"})
    max_dt: float = Field(
        0.0,
        description="Largest time step, in units of 1/gammadot; 0 sets no cap.",
        json_schema_extra={"allowed": "a finite number >= 0 (0 = no cap)"})
    volume_correction: bool = Field(
        False,
        description="Remove the spurious volume flux from the node velocity at every "
                    "evaluation; the volume drift rate is recorded either way.")
    max_volume_change: float = Field(
        0.1,
        description="Guard: the run stops with an instability error when |V / V0 - 1| exceeds "
                    "this fraction.",
        json_schema_extra={"allowed": "a finite number > 0"})
    max_area_change: float = Field(
        2.0,
        description="Guard: the run stops with an instability error when |A / A0 - 1| exceeds "
                    "this fraction.",
        json_schema_extra={"allowed": "a finite number > 0"})
    max_energy: float = Field(
        100.0,
        description="Guard: the run stops with an instability error when the membrane energy "
                    "per unit rest area exceeds this, in units of G.",
        json_schema_extra={"allowed": "a finite number > 0"})
    tolerance: float = Field(
        0.0,
        description="Error-controlled stepping when > 0: the bound on the estimated local error "
                    "of the node positions per unit time (AB3 - AB2 difference under scheme ab2, "
                    "AB4 - AB3 under ab3, there the median of its last 7 steps, the PECE error "
                    "from the fourth difference under abm4, the median of its last 9; largest "
                    "over the nodes), in units of a per 1/gammadot; dt_factor and "
                    "bending_dt_factor then cap the step (stability) and default to 0.08 and 0.4 "
                    "at viscosity_ratio 1 (x 6/11 under ab3, x 1.67 under abm4), "
                    "scaled with the viscosity ratio (x (1 + lambda) / 2 below 1, x (1 + 0.4 "
                    "(lambda - 1)) above, held from lambda 20 on). 0 = the fixed rule "
                    "dt = dt_factor Ca l_min.",
        json_schema_extra={"allowed": "a finite number >= 0 (0 = fixed rule); needs scheme = \"ab2\", \"ab3\" or \"abm4\""})

    @model_validator(mode="before")
    @classmethod
    def _tolerance_caps(cls, data: Any) -> Any:
        """Under a tolerance, the stability caps not given default to the error-controlled
        ones at lambda = 1 (the scene fills them in first at its own lambda, see
        Scene._tolerance_caps); the resolved scene lists them, so a resume reproduces the run."""
        if _positive_tolerance(data):
            from capsule_fem.stepping.control import tolerance_caps
            dt_factor, bending_dt_factor = tolerance_caps(1.0, data.get("scheme", "ab2"))
            data = {"dt_factor": dt_factor, "bending_dt_factor": bending_dt_factor, **data}
        return data

    @field_validator("tolerance")
    @classmethod
    def _tol(cls, v: float, info: ValidationInfo) -> float:
        v = _non_negative(v, note=" (0 = fixed rule)")
        if v > 0 and info.data.get("scheme", "ab2") not in ("ab2", "ab3", "abm4"):
            raise ValueError(f'> 0 needs scheme = "ab2", "ab3" or "abm4" (the error estimates are '
                             f'those of the Adams schemes), got scheme = "{info.data["scheme"]}"')
        return v

    @field_validator("t_end", "dt_factor", "bending_dt_factor", "max_volume_change",
                     "max_area_change", "max_energy")
    @classmethod
    def _pos(cls, v: float, info: ValidationInfo) -> float:
        return _positive(v, {"t_end": 1e6, "dt_factor": 1e3, "bending_dt_factor": 1e3}.get(info.field_name))

    @field_validator("max_dt")
    @classmethod
    def _nonneg(cls, v: float) -> float:
        return _non_negative(v, note=" (0 = no cap)")


class OutputSection(_Section):
    dir: str = Field(
        "runs/example",
        description="Run directory, relative to the current directory; capsule-fem run --out "
                    "overrides it.",
        json_schema_extra={"allowed": "a non-empty directory path (string)"})
    diagnostics_every: float = Field(
        0.05,
        description="Simulated time between two records of diagnostics.h5, in units of 1/gammadot.",
        json_schema_extra={"allowed": "a finite number > 0"})
    vtk_every: float = Field(
        1.0,
        description="Simulated time between two VTK frames, in units of 1/gammadot; 0 writes "
                    "no VTK series.",
        json_schema_extra={"allowed": "a finite number >= 0 (0 = no VTK)"})
    checkpoint_every: float = Field(
        10.0,
        description="Simulated time between two checkpoints, in units of 1/gammadot; 0 writes "
                    "one only at the end.",
        json_schema_extra={"allowed": "a finite number >= 0 (0 = only at the end)"})
    average_window: float = Field(
        50.0,
        description="Length of the trailing time window of the averages in summary.json, in "
                    "units of 1/gammadot (the paper's t_avg = 50).",
        json_schema_extra={"allowed": "a finite number > 0"})
    log_every_s: float = Field(
        30.0,
        description="Wall-clock seconds between two progress lines when the output is not a "
                    "terminal.",
        json_schema_extra={"allowed": "a finite number > 0"})
    interpolate_diagnostics: bool = Field(
        False,
        description="Under a tolerance (time.tolerance > 0), or with time.scheme = \"abm4\", "
                    "take each diagnostics record from "
                    "the time step that passes its time (the Adams polynomial of that "
                    "step at the record's time; at viscosity_ratio != 1 the velocity from the "
                    "extrapolated double-layer density), instead of landing a step on it: the "
                    "steps then do not depend on output.diagnostics_every. VTK frames, "
                    "checkpoints and time.t_end are still landed on (and a run's first step ends on a record it would pass).",
        json_schema_extra={"allowed": "true | false (true needs time.tolerance > 0 or scheme \"abm4\")"})
    # left out of the dump at its default, so scenes that do not use it resolve as before
    LEFT_OUT_AT_DEFAULT = ("interpolate_diagnostics",)

    @field_validator("diagnostics_every", "average_window", "log_every_s")
    @classmethod
    def _pos(cls, v: float) -> float:
        return _positive(v)

    @field_validator("vtk_every", "checkpoint_every")
    @classmethod
    def _nonneg(cls, v: float) -> float:
        return _non_negative(v, note=" (0 = off)")

    @field_validator("dir")
    @classmethod
    def _dir(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("must be a non-empty directory path")
        return v


class Scene(BaseModel):
    """A validated scene; see the module docstring for the keys."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, strict=True)
    capsule: CapsuleSection = Field(default_factory=CapsuleSection)
    membrane: MembraneSection = Field(default_factory=MembraneSection)
    flow: FlowSection = Field(default_factory=FlowSection)
    time: TimeSection = Field(default_factory=TimeSection)
    output: OutputSection = Field(default_factory=OutputSection)
    # the accuracy preset the scene was resolved with (None: none); private, so the
    # sections, scene_to_dict and everything that walks them are as without presets
    _accuracy: str | None = PrivateAttr(default=None)

    @model_validator(mode="before")
    @classmethod
    def _tolerance_caps(cls, data: Any) -> Any:
        """Under a tolerance, the stability caps not given default to the error-controlled
        ones at the scene's viscosity ratio (capsule_fem.stepping.control.tolerance_caps:
        the explicit limits grow with lambda, and shrink below lambda = 1)."""
        if not isinstance(data, dict) or not _positive_tolerance(data.get("time")):
            return data
        flow = data.get("flow")
        lam = flow.get("viscosity_ratio", 1.0) if isinstance(flow, dict) else 1.0
        if isinstance(lam, bool) or not isinstance(lam, (int, float)) or not (0.0 < lam < float("inf")):
            return data      # the flow table's own check reports it
        from capsule_fem.stepping.control import tolerance_caps
        dt_factor, bending_dt_factor = tolerance_caps(float(lam), data["time"].get("scheme", "ab2"))
        return {**data, "time": {"dt_factor": dt_factor, "bending_dt_factor": bending_dt_factor,
                                 **data["time"]}}

    @property
    def accuracy(self) -> str | None:
        """Name of the accuracy preset (``ACCURACY_PRESETS``) or None."""
        return self._accuracy

    @property
    def is_drop(self) -> bool:
        """A constant-tension interface: no shear resistance, nodes not material."""
        return self.membrane.law == "tension"


_SECTIONS = {name: f.annotation for name, f in Scene.model_fields.items()}


def _allowed(section: str, key: str) -> str:
    """Human description of the allowed values of section.key."""
    cls = _SECTIONS.get(section)
    if cls is None or key not in cls.model_fields:
        return ""
    f = cls.model_fields[key]
    extra = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
    if extra.get("allowed"):
        return extra["allowed"]
    ann = f.annotation
    args = getattr(ann, "__args__", None)
    if args and all(isinstance(a, str) for a in args):
        return " | ".join(f'"{a}"' for a in args)
    if ann is bool:
        return "true | false"
    return getattr(ann, "__name__", str(ann))


def os_error_reason(exc: BaseException) -> str:
    """The reason of an OSError without the (possibly very long) file name; else the message."""
    return exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)


def _short(v, n: int = 60) -> str:
    """repr of an offending value, cut to ``n`` characters (a 400-digit integer...)."""
    r = repr(v).replace("\n", " ")
    return r if len(r) <= n else r[: n - 3] + "..."


def _check_record_counts(scene: "Scene", source: str) -> None:
    t_end = scene.time.t_end
    for key, most in MAX_RECORDS.items():
        every = getattr(scene.output, key)
        if every > 0 and t_end / every > most:
            raise SceneError(f"{source}: output.{key}: {every:g} gives {t_end / every:.3g} outputs over "
                             f"time.t_end = {t_end:g}; allowed: at most {_e(most)} per run, i.e. "
                             f"output.{key} >= {t_end / most:.3g}")


def _check_interpolation(scene: "Scene", source: str) -> None:
    """output.interpolate_diagnostics needs the error controller's history (a tolerance),
    or ABM4, whose corrector gives it under the fixed rule."""
    if (scene.output.interpolate_diagnostics and not scene.time.tolerance > 0
            and scene.time.scheme != "abm4"):
        raise SceneError(f"{source}: output.interpolate_diagnostics: true needs time.tolerance > 0 "
                         "or time.scheme = \"abm4\" (the fixed rule of the Adams-Bashforth schemes "
                         "lands a step on every record); allowed: false, or set time.tolerance")


def _check_rest_analytic(scene: "Scene", source: str) -> None:
    """membrane.spontaneous_curvature = "rest-analytic" needs an analytic rest shape."""
    if scene.membrane.spontaneous_curvature == "rest-analytic" and scene.capsule.shape not in SHAPES:
        raise SceneError(f'{source}: membrane.spontaneous_curvature: "rest-analytic" needs '
                         f'capsule.shape = "sphere", "prolate" or "oblate" (the exact rest surface), '
                         f'got the mesh file {_short(scene.capsule.shape)}; allowed with a mesh '
                         f'file: "rest" or a number in [-1e3, 1e3]')


def _format_errors(exc: ValidationError, source: str) -> str:
    lines = []
    for err in exc.errors():
        loc = [str(x) for x in err["loc"]]
        # drop pydantic's union-branch labels, e.g. ('membrane', 'spontaneous_curvature', 'float')
        if len(loc) > 2:
            loc = loc[:2]
        key = ".".join(loc)
        if err["type"] == "extra_forbidden":
            if len(loc) == 1:
                allowed = ", ".join(f"[{s}]" for s in _SECTIONS)
                lines.append(f"{source}: unknown section [{key}]; allowed sections: {allowed}")
            else:
                sec = loc[0]
                fields = _SECTIONS[sec].model_fields if sec in _SECTIONS else {}
                allowed = ", ".join(fields)
                hint = ""
                if loc[1].endswith("_rad") and loc[1][:-4] + "_deg" in fields:
                    hint = f" (angles are in degrees: use {sec}.{loc[1][:-4]}_deg)"
                lines.append(f"{source}: unknown key {key}{hint}; allowed keys in [{sec}]: {allowed}")
            continue
        if len(loc) == 1 and loc[0] in _SECTIONS:
            lines.append(f"{source}: [{key}] must be a table of keys, got {err.get('input')!r}")
            continue
        allowed = _allowed(*loc) if len(loc) == 2 else ""
        msg = err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        got = err.get("input")
        text = f"{source}: {key}: {msg}"
        if ("got" not in msg and got is not None and not isinstance(got, dict)
                and repr(got) not in msg):
            text += f" (got {_short(got)})"
        if allowed and allowed not in text:
            text += f"; allowed: {allowed}"
        lines.append(text)
    # several errors per key come from union branches; keep the first per key
    seen, out = set(), []
    for ln in lines:
        k = ln.split(": ")[1] if ": " in ln else ln
        if k not in seen:
            seen.add(k)
            out.append(ln)
    # one line even when a key or value holds a line break (keys are free text in TOML)
    return "; ".join(out).replace("\r", "\\r").replace("\n", "\\n")


def _parse_value(text: str) -> Any:
    """An override value: any TOML value (number, bool, array, quoted string) or a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (ValueError, RecursionError):  # TOMLDecodeError, an integer of > 4300 digits, deep nesting
        return text


def apply_overrides(data: dict, overrides) -> dict:
    """Apply ``["section.key=value", ...]`` to a raw scene dict (a copy is returned)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for item in overrides or ():
        if "=" not in item:
            raise SceneError(f"--set {item!r}: expected section.key=value")
        path, value = item.split("=", 1)
        parts = path.strip().split(".")
        if (len(parts) != 2 or not all(parts)) and parts != [ACCURACY_KEY]:
            raise SceneError(f"--set {item!r}: expected section.key=value with exactly one dot, "
                             f"e.g. flow.capillary_number=0.1")
        if len(parts) == 1 and parts[0] == ACCURACY_KEY:  # the one top-level key
            out[ACCURACY_KEY] = _parse_value(value.strip())
            continue
        sec, key = parts
        if sec not in _SECTIONS:
            allowed = ", ".join(_SECTIONS)
            raise SceneError(f"--set {item!r}: unknown section {sec!r}; allowed sections: {allowed}")
        table = out.setdefault(sec, {})
        if not isinstance(table, dict):
            raise SceneError(f"--set {item!r}: [{sec}] is not a table in the scene file")
        table[key] = _parse_value(value.strip())
    return out


def preset_defaults(name: str, scheme: str = "ab2") -> dict:
    """The defaults that accuracy preset ``name`` sets in a scene whose ``time.scheme`` is
    ``scheme``: ACCURACY_PRESETS[name] with SCHEME_PRESETS[scheme][name] over it,
    {section: {key: value}} (KeyError for an unknown preset)."""
    out = {sec: dict(keys) for sec, keys in ACCURACY_PRESETS[name].items()}
    for sec, keys in SCHEME_PRESETS.get(scheme, {}).get(name, {}).items():
        out.setdefault(sec, {}).update(keys)
    return out


def _apply_preset(data: dict, source: str) -> tuple[dict, str | None]:
    """Remove the top-level ``accuracy`` key and fill in the defaults of its preset
    (keys present in the data win).  Returns (data, preset name or None)."""
    if ACCURACY_KEY not in data:
        return data, None
    name = data[ACCURACY_KEY]
    if not isinstance(name, str) or name not in ACCURACY_PRESETS:
        allowed = " | ".join(f'"{k}"' for k in ACCURACY_PRESETS)
        raise SceneError(f"{source}: {ACCURACY_KEY}: unknown accuracy preset (got {_short(name)}); "
                         f"allowed: {allowed} (or no {ACCURACY_KEY} key)")
    out = {k: v for k, v in data.items() if k != ACCURACY_KEY}
    time = out.get("time")
    scheme = time.get("scheme", "ab2") if isinstance(time, dict) else "ab2"
    given = out.get("output", {})
    for sec, keys in preset_defaults(name, scheme if isinstance(scheme, str) else "ab2").items():
        table = out.get(sec, {})
        if isinstance(table, dict):  # a non-table is reported by the validation below
            out[sec] = {**keys, **table}
    # the interpolated records need a tolerance: a scene that turns it off keeps the landing
    time, output = out.get("time"), out.get("output")
    if (isinstance(time, dict) and isinstance(output, dict) and isinstance(given, dict)
            and "interpolate_diagnostics" not in given and not _positive_tolerance(time)):
        out["output"] = {k: v for k, v in output.items() if k != "interpolate_diagnostics"}
    return out, name


def parse_scene(data: dict, source: str = "scene", base_dir: str | Path = ".",
                resolved: bool = False) -> Scene:
    """Validate a raw dict (as read from TOML) into a :class:`Scene`.

    A top-level ``accuracy`` key selects a preset of defaults (``ACCURACY_PRESETS``);
    keys given in ``data`` override it.  ``resolved``: ``data`` is a resolved scene
    (:func:`scene_to_toml`), in which every value the preset led to is written out and a key
    that is absent holds its default: the preset's name is kept but its defaults are not
    applied again (so the scene does not change when the preset table does)."""
    if not isinstance(data, dict):
        raise SceneError(f"{source}: a scene must be a table of sections")
    if resolved and ACCURACY_KEY in data:
        name = data[ACCURACY_KEY]
        _apply_preset({ACCURACY_KEY: name}, source)       # the name must still be a preset
        data, preset = {k: v for k, v in data.items() if k != ACCURACY_KEY}, name
    else:
        data, preset = _apply_preset(data, source)
    try:
        scene = Scene.model_validate(data, context={"base_dir": str(base_dir)})
    except ValidationError as exc:
        raise SceneError(_format_errors(exc, source)) from None
    _check_record_counts(scene, source)
    _check_rest_analytic(scene, source)
    _check_interpolation(scene, source)
    scene._accuracy = preset
    return scene


def load_scene(path, overrides=None) -> Scene:
    """Read, override and validate a scene file; raises :class:`SceneError`.

    ``overrides`` are strings ``"section.key=value"`` whose value is parsed as a
    TOML value (so ``3``, ``0.1``, ``true``, ``[90, 5]`` and ``"text"`` work) or,
    if that fails, taken as a bare string (``capsule.shape=sphere``).
    """
    path = Path(path)
    try:
        found = path.is_file()
    except OSError as exc:  # e.g. a name longer than the OS allows
        raise SceneError(f"{path}: cannot be a scene file ({os_error_reason(exc)})") from None
    if not found:
        raise SceneError(f"{path}: scene file not found")
    try:
        data = tomllib.loads(path.read_text())
    except ValueError as exc:  # TOMLDecodeError, UnicodeDecodeError, an integer of > 4300 digits
        raise SceneError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:  # unreadable (permissions)
        raise SceneError(f"{path}: cannot be read ({os_error_reason(exc)})") from None
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise SceneError(f"{path}: not valid TOML here ({TOO_DEEP})") from None
    data = apply_overrides(data, overrides)
    return parse_scene(data, source=str(path), base_dir=path.resolve().parent)


def scene_to_dict(scene: Scene) -> dict:
    """Plain dict of the resolved scene's sections (JSON/TOML-ready).  The accuracy
    preset's name is not in it (its values are): see :func:`scene_to_toml`."""
    return scene.model_dump(mode="json")


def scene_to_toml(scene: Scene) -> str:
    """The resolved scene as TOML; ``parse_scene(tomllib.loads(text))`` gives it back.
    A scene resolved with an accuracy preset starts with ``accuracy = "<name>"``; every
    resolved value follows explicitly, so the text gives the same scene."""
    import tomli_w
    d = scene_to_dict(scene)
    if scene.accuracy is not None:
        d = {ACCURACY_KEY: scene.accuracy, **d}
    return tomli_w.dumps(d)


def scene_from_toml(text: str, source: str = "scene") -> Scene:
    """The scene of a resolved TOML text (:func:`scene_to_toml`: ``DIR/scene.toml``, a
    checkpoint's scene): an ``accuracy`` key there names the preset the values came from and
    sets no defaults (``parse_scene(..., resolved=True)``)."""
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise SceneError(f"{source}: not valid TOML ({exc})") from None
    except RecursionError:
        raise SceneError(f"{source}: not valid TOML here ({TOO_DEEP})") from None
    return parse_scene(data, source=source, resolved=True)


# keys that may differ between a checkpoint's scene and the scene given to --resume
RESUMABLE_CHANGES = {("time", "t_end")} | {("output", k) for k in
                                           ("dir", "vtk_every", "log_every_s", "average_window")}


def scene_differences(a: Scene, b: Scene) -> list[str]:
    """The keys (other than RESUMABLE_CHANGES) in which scene ``a`` differs from ``b``,
    each as "section.key (checkpoint: B, now: A)"."""
    da, db = scene_to_dict(a), scene_to_dict(b)
    out = []
    for sec in da:
        # every key of the section: those left out of a dump at their default (time.tolerance,
        # membrane.spontaneous_curvature_laplacian) are compared at that default
        fields = _SECTIONS[sec].model_fields if sec in _SECTIONS else {}
        keys = list(da[sec]) + [k for k in fields if k not in da[sec]]
        for key in keys:
            if (sec, key) in RESUMABLE_CHANGES:
                continue
            miss = fields[key].default if key in fields else None
            va, vb = da[sec].get(key, miss), db.get(sec, {}).get(key, miss)
            if va != vb:
                out.append(f"{sec}.{key} (checkpoint: {vb!r}, now: {va!r})")
    return out
