"""The scene as a whole: the five sections, the checks that read more than one of them, and
:func:`parse_scene`, which turns a raw table (as read from TOML) into a :class:`Scene`."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from .base import IMPLICIT_SCHEMES, MAX_RECORDS, SCHEMES, SHAPES, SceneError, _e, _either, _short
from .capsule import CapsuleSection
from .errors import format_errors
from .flow import FlowSection
from .membrane import MembraneSection
from .output import OutputSection
from .presets import ACCURACY_KEY, apply_preset
from .sections import SECTIONS as _SECTIONS
from .timing import TimeSection, positive_tolerance

__all__ = ["Scene", "parse_scene", "scene_to_dict", "scene_differences", "RESUMABLE_CHANGES"]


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
        if not isinstance(data, dict) or not positive_tolerance(data.get("time")):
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



def _check_record_counts(scene: "Scene", source: str) -> None:
    t_end = scene.time.t_end
    for key, most in MAX_RECORDS.items():
        every = getattr(scene.output, key)
        if every > 0 and t_end / every > most:
            raise SceneError(f"{source}: output.{key}: {every:g} gives {t_end / every:.3g} outputs over "
                             f"time.t_end = {t_end:g}; allowed: at most {_e(most)} per run, i.e. "
                             f"output.{key} >= {t_end / most:.3g}")


# the schemes whose fixed rule leaves a polynomial between steps (ABM4's corrector, the
# Rosenbrock-W methods' Hermite output), so records need not land on steps
_LAND_FREE = ("abm4",) + IMPLICIT_SCHEMES


def _check_interpolation(scene: "Scene", source: str) -> None:
    """output.interpolate_diagnostics needs the error controller's history (a tolerance),
    or a scheme of _LAND_FREE, whose step gives it under the fixed rule."""
    if (scene.output.interpolate_diagnostics and not scene.time.tolerance > 0
            and scene.time.scheme not in _LAND_FREE):
        raise SceneError(f"{source}: output.interpolate_diagnostics: true needs time.tolerance > 0 "
                         f"or time.scheme = {_either(_LAND_FREE)} (the fixed rule of the "
                         "Adams-Bashforth schemes lands a step on every record); allowed: false, "
                         "or set time.tolerance")


# the smallest product of a step factor and Ca a scene may give: the step dt_factor Ca l_min
# (or bending_dt_factor Ca l_min^3 / kB) must stay a normal float at any mesh
SMALLEST_STEP_SCALE = 1e-200


def _check_step_scale(scene: "Scene", source: str) -> None:
    """A step that underflows can never end the run: refused, naming the key."""
    ca = scene.flow.capillary_number
    keys = [("dt_factor", scene.time.dt_factor)]
    if scene.membrane.bending_modulus > 0.0:
        keys.append(("bending_dt_factor", scene.time.bending_dt_factor))
    for key, factor in keys:
        if factor * ca < SMALLEST_STEP_SCALE:
            raise SceneError(f"{source}: time.{key}: {factor:g} with flow.capillary_number = {ca:g} "
                             f"gives a time step that underflows; allowed: time.{key} x "
                             f"flow.capillary_number >= {SMALLEST_STEP_SCALE:g}")


def _check_implicit(scene: "Scene", source: str) -> None:
    """A linearly implicit time.scheme linearises an elastic membrane's load: not for a drop."""
    if scene.time.scheme in IMPLICIT_SCHEMES and scene.is_drop:
        explicit = ", ".join(f'"{s}"' for s in SCHEMES if s not in IMPLICIT_SCHEMES)
        raise SceneError(f'{source}: time.scheme: "{scene.time.scheme}" needs an elastic membrane (membrane.law '
                         f'"skalak" or "neo-hookean"), got membrane.law = "tension"; allowed with a '
                         f'drop: {explicit}')


def _check_rest_analytic(scene: "Scene", source: str) -> None:
    """membrane.spontaneous_curvature = "rest-analytic" needs an analytic rest shape."""
    if scene.membrane.spontaneous_curvature == "rest-analytic" and scene.capsule.shape not in SHAPES:
        raise SceneError(f'{source}: membrane.spontaneous_curvature: "rest-analytic" needs '
                         f'capsule.shape = "sphere", "prolate" or "oblate" (the exact rest surface), '
                         f'got the mesh file {_short(scene.capsule.shape)}; allowed with a mesh '
                         f'file: "rest" or a number in [-1e3, 1e3]')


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
        apply_preset({ACCURACY_KEY: name}, source)       # the name must still be a preset
        data, preset = {k: v for k, v in data.items() if k != ACCURACY_KEY}, name
    else:
        data, preset = apply_preset(data, source)
    try:
        scene = Scene.model_validate(data, context={"base_dir": str(base_dir)})
    except ValidationError as exc:
        raise SceneError(format_errors(exc, source)) from None
    _check_record_counts(scene, source)
    _check_rest_analytic(scene, source)
    _check_interpolation(scene, source)
    _check_implicit(scene, source)
    _check_step_scale(scene, source)
    scene._accuracy = preset
    return scene



def scene_to_dict(scene: Scene) -> dict:
    """Plain dict of the resolved scene's sections (JSON/TOML-ready).  The accuracy
    preset's name is not in it (its values are): see :func:`scene_to_toml`."""
    return scene.model_dump(mode="json")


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
