"""Stage ``domain.carrier:{auto, sphere, spectral}``: the coefficients the embedder marks."""

from __future__ import annotations

import dataclasses
import sys
from typing import Literal

from meshmark.flow import StageContext, hookimpl, stage
from meshmark.plugins.domain.sampling import (
    MAX_BASIS,
    MAX_SAMPLES,
    MIN_VERTICES,
    MeshTooSmall,
    spectral_domain,
)
from meshmark.plugins.prepare import Prepared
from meshmark.plugins.prepare.stages import carried_as_is
from meshmark.plugins.wavelet import Coefficients

Parameterizer = Literal["cmcf", "progressive", "radial"]
Wavelet = Literal["linear", "linear-lifting", "butterfly", "butterfly-lifting"]


@dataclasses.dataclass(eq=False)
class Carrier(Coefficients):
    """Coefficients with the domain they live on; ``auto``: chosen by ``domain.carrier:auto``, so the
    embedder may still move a spherical mark that the mesh cannot carry to the spectral domain."""

    domain: str = "sphere"
    auto: bool = False
    diagnostics: dict = dataclasses.field(default_factory=dict)
    prepared: Prepared | None = None  # when not the pipeline's own preparation (spectral fallback)


class SphereFailed(ValueError):
    """The spherical path failed on a mesh it should fit (an internal error, reported plainly)."""


def sphere_coefficients(prepared: Prepared, parameterizer: str, wavelet: str, levels: int,
                        context: StageContext) -> Coefficients:
    """The spherical path, as the pipeline's ``parameterize.sphere -> sample.sphere ->
    wavelet.analyze`` nodes run it (same stages, same defaults, so the same bytes)."""
    from meshmark.plugins.parameterize import stages as P
    from meshmark.plugins.sample.stages import sample
    from meshmark.plugins.wavelet import stages as W

    parameterize = {"cmcf": P.sphere_cmcf, "progressive": P.sphere_progressive, "radial": P.sphere_radial}
    analyze = {"linear": W.analyze_linear, "linear-lifting": W.analyze_linear_lifting,
               "butterfly": W.analyze_butterfly, "butterfly-lifting": W.analyze_butterfly_lifting}
    if parameterizer not in parameterize or wavelet not in analyze:
        raise ValueError(f"unknown parameterizer {parameterizer!r} or wavelet {wavelet!r}; "
                         f"use one of {sorted(parameterize)} and {sorted(analyze)}")
    try:
        sphere = parameterize[parameterizer](prepared.mesh, context=context)
        c = analyze[wavelet](sample(sphere), levels=levels)
        diagnostics = {"method": parameterizer, "bijective": bool(sphere.bijective), **sphere.diagnostics}
        return Carrier(c.transform, c.values, c.sampling, domain="sphere", diagnostics=diagnostics)
    except ValueError:
        raise
    except Exception as exc:  # an internal error must not reach the user as a traceback
        raise SphereFailed(f"the spherical parameterization failed on this mesh ({type(exc).__name__}: {exc}); "
                           "mark it on the spectral domain: --set domain=spectral") from exc


def spectral_coefficients(prepared: Prepared, max_samples: int = MAX_SAMPLES,
                          max_basis: int = MAX_BASIS) -> Coefficients:
    """The spectral domain of the mesh and the coefficients of its sample positions.

    A preparation for the sphere (holes patched, pinched vertices split) is first redone as it is
    (:func:`plugins.prepare.stages.carried_as_is`); the carrier then holds that preparation."""
    own = carried_as_is(prepared)
    mesh = own.mesh
    sampling = spectral_domain(mesh.V, mesh.F, name=mesh.name, max_samples=max_samples, max_basis=max_basis)
    return Carrier(sampling.transform, sampling.transform.analyze(sampling.P), sampling, domain="spectral",
                   prepared=None if own is prepared else own)


def _check_size(prepared: Prepared) -> None:
    n = int(prepared.mesh.n_vertices)
    if n < MIN_VERTICES:
        raise MeshTooSmall(f"too small to carry a mark: {n} vertices, at least {MIN_VERTICES} needed; "
                           "mark a finer version of this mesh (subdivide it in a mesh editor)")


@stage("domain.carrier", "auto")
def carrier_auto(
    prepared: Prepared,
    *,
    parameterizer: Parameterizer = "cmcf",
    wavelet: Wavelet = "butterfly-lifting",
    levels: int = 3,
    max_samples: int = MAX_SAMPLES,
    max_basis: int = MAX_BASIS,
    context: StageContext,
) -> Coefficients:
    """The spherical domain where it fits (``prepared.domain == "sphere"``: one closed genus-0
    manifold part), the spectral domain otherwise or when the spherical map fails (the embedder
    also moves to the spectral domain when the sphere's bands cannot carry the mark)."""
    _check_size(prepared)
    if prepared.domain == "sphere":
        try:
            return dataclasses.replace(sphere_coefficients(prepared, parameterizer, wavelet, levels, context),
                                       auto=True)
        except ValueError as exc:
            context.warn(f"{prepared.mesh.name}: spherical path failed ({exc}); using the spectral domain")
    elif prepared.refusal:
        context.warn(f"{prepared.mesh.name}: spectral domain ({prepared.refusal.split(':')[0]})")
    return spectral_coefficients(prepared, max_samples, max_basis)


@stage("domain.carrier", "sphere")
def carrier_sphere(
    prepared: Prepared,
    *,
    parameterizer: Parameterizer = "cmcf",
    wavelet: Wavelet = "butterfly-lifting",
    levels: int = 3,
    context: StageContext,
) -> Coefficients:
    """Spherical parameterization, regular sphere sampling, spherical wavelets (genus 0 only)."""
    _check_size(prepared)
    return sphere_coefficients(prepared, parameterizer, wavelet, levels, context)


@stage("domain.carrier", "spectral")
def carrier_spectral(
    prepared: Prepared,
    *,
    parameterizer: Parameterizer = "cmcf",
    wavelet: Wavelet = "butterfly-lifting",
    levels: int = 3,
    max_samples: int = MAX_SAMPLES,
    max_basis: int = MAX_BASIS,
) -> Coefficients:
    """Laplacian eigenbasis of a sample graph on the surface: any topology, no parameterization.

    ``parameterizer``, ``wavelet`` and ``levels`` belong to the spherical domain and are not
    used here (the embed pipeline passes the same params to every ``domain.carrier`` impl)."""
    _check_size(prepared)
    return spectral_coefficients(prepared, max_samples, max_basis)


@hookimpl
def meshmark_register_stages(registry) -> None:
    """Register this family's stages: the hook every meshmark plugin implements."""
    registry.add_module(sys.modules[__name__])
