"""``glassloc_glass``: a Mitsuba 3 path tracer whose shadow rays pass through glass (a simplified light transport).

Why: with the stock ``path`` integrator, light reaches a diffuse surface under or behind glass only through
caustic paths (diffuse -> glass -> glass -> lamp), which a path tracer finds by chance: the table under and behind
every cup is speckled even at spp 64. This integrator changes the transport *after the first non-specular vertex*:

- Shadow (emitter-sampling) rays pass straight through dielectric (glass) surfaces, each crossing multiplying the
  light by the Fresnel transmittance ``1 - F(cos theta)`` of that interface (unpolarised, the dielectric's own ior),
  evaluated as for a ray entering the glass at that angle (so there is no spurious total internal reflection on
  the unrefracted exit; exact for parallel faces by reciprocity).
  Any opaque surface blocks them as usual.
- Path rays continued from a non-specular vertex also pass straight through glass with the same ``1 - F`` weight,
  so emitter sampling and BSDF sampling sample the same (straight) paths and MIS stays consistent.
- Camera paths before the first non-specular vertex are traced exactly as ``path`` does: specular reflection and
  refraction at glass are sampled from the dielectric BSDF (Fresnel-weighted choice), and emitters seen through
  any chain of specular bounces are added fully. So everything the camera sees *through* or *in* the glass
  (refraction of the background, Fresnel reflections, highlights of the lamp) is physically traced.

Two unbiased variance reductions (integrator properties, both on by default):

- ``sample_all_emitters``: every emitter (sky and lamp) gets its own shadow ray at each non-specular vertex,
  instead of one emitter chosen at random (MIS then uses each emitter's own pdf);
- ``split_reflection``: on camera chains, at each glass surface the emitter seen in the mirror direction is
  added with its exact Fresnel weight ``F``, and the sampled reflection ray skips that same emitter hit (the
  stock tracer picks reflection with probability F, so lamp highlights in glass are fireflies at low spp).

What it leaves out (deliberately, so name it when you interpret pictures):

- caustics: light focused or deflected by glass onto diffuse surfaces (light through glass arrives straight, with
  only Fresnel loss; the bright caustic lines and the refracted displacement of shadows are missing);
- light reflected by glass onto diffuse surfaces (the ``F`` part of an interface is dropped for shadow rays and
  for paths after a non-specular vertex), and inter-reflections inside the glass wall for those rays;
- dispersion (single ior per object, RGB rendering), absorption inside glass (the scene's dielectrics have none),
  polarisation, participating media.

Needs a JIT variant (``llvm_ad_rgb``): the whole sample() is traced into one kernel. On ``scalar_rgb`` it runs
but calls Python per sample (very slow).
"""

from __future__ import annotations

import functools

import drjit as dr
import mitsuba as mi

NAME = "glassloc_glass"


def _mis_weight(pdf_a, pdf_b):
    """Power heuristic (beta 2) weight of strategy a; 0 where both pdfs vanish."""
    a2 = dr.square(pdf_a)
    w = a2 / (a2 + dr.square(pdf_b))
    return dr.detach(dr.select(dr.isfinite(w), w, 0))


def glass_transmittance(si, bsdf, active, *, as_entering: bool = False):
    """Fresnel transmittance 1 - F of the dielectric interface at ``si`` (0 where TIR or not glass).

    The smooth ``dielectric`` BSDF, asked to sample with sample1 -> 1, selects transmission with probability
    (and pdf) exactly ``1 - F(cos theta_i, eta)`` for its own eta and for the side the ray arrives from;
    reading the pdf back avoids duplicating per-object iors here.

    ``as_entering=True`` evaluates the interface as if the ray arrived from outside at the same angle. Used for
    straight (unrefracted) crossings: a real ray leaving a wall does so at its refracted angle, whose
    transmittance equals the entering one (reciprocity, exact for parallel faces); evaluating the straight ray's
    angle from inside would add spurious total internal reflection beyond 41.8 deg and block the light.
    """
    ctx = mi.BSDFContext()
    si = mi.SurfaceInteraction3f(si)
    if as_entering:
        si.wi = mi.Vector3f(si.wi.x, si.wi.y, dr.abs(si.wi.z))
    bs, _ = bsdf.sample(ctx, si, mi.Float(1.0 - 1e-7), mi.Point2f(0.5, 0.5), active)
    trans = active & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Transmission)
    return dr.select(trans, bs.pdf, 0.0)


@functools.cache
def _register(variant: str) -> str:
    """Define the integrator class against ``variant``'s Mitsuba types and register it (once per variant)."""
    if mi.variant() != variant:
        raise RuntimeError(f"Mitsuba variant is {mi.variant()}, expected {variant}")

    class GlassShadowIntegrator(mi.SamplingIntegrator):
        """Path tracer with shadow rays through glass attenuated by (1 - Fresnel); see the module docstring."""

        def __init__(self, props: mi.Properties):
            super().__init__(props)
            self.max_depth = int(props.get("max_depth", 16))
            self.max_crossings = int(props.get("max_glass_crossings", 24))
            # Variance reduction (both unbiased; off = plain one-emitter, Fresnel-choice path tracing):
            self.all_emitters = bool(props.get("sample_all_emitters", True))
            self.split_reflection = bool(props.get("split_reflection", True))

        @dr.syntax
        def shadow_transmittance(self, scene, si, ds, active):
            """Product of (1 - F) over the glass interfaces between ``si`` and the emitter sample; 0 if blocked."""
            tr = mi.Float(1.0)
            ray = si.spawn_ray_to(ds.p)
            n = mi.UInt32(0)
            active = mi.Bool(active)
            while active:
                hit = scene.ray_intersect(ray, mi.RayFlags.All, False, active)
                blocked = active & hit.is_valid()
                bsdf = hit.bsdf(ray)
                glass = blocked & mi.has_flag(bsdf.flags(), mi.BSDFFlags.DeltaTransmission)
                t = glass_transmittance(hit, bsdf, glass, as_entering=True)
                tr = dr.select(blocked, tr * dr.select(glass, t, 0.0), tr)
                ray = dr.select(glass, hit.spawn_ray_to(ds.p), ray)
                n += 1
                active = glass & (tr > 0)
                exhausted = active & (n >= self.max_crossings)  # too many interfaces: count as blocked
                tr = dr.select(exhausted, 0.0, tr)
                active &= ~exhausted
            return tr

        def add_direct(self, scene, ctx, si, bsdf, ds_em, em_w, beta, L, active):
            """L + beta * MIS * BSDF * emitter weight * through-glass transmittance of one emitter sample."""
            active = active & (ds_em.pdf != 0.0)
            tr = self.shadow_transmittance(scene, si, ds_em, active)
            bsdf_val, bsdf_pdf = bsdf.eval_pdf(ctx, si, si.to_local(ds_em.d), active)
            mis_em = dr.select(ds_em.delta, 1.0, _mis_weight(ds_em.pdf, bsdf_pdf))
            return dr.select(active, L + beta * mis_em * bsdf_val * em_w * tr, L)

        @dr.syntax
        def sample(self, scene, sampler, ray, medium=None, active=True):
            ctx = mi.BSDFContext()
            ray = mi.Ray3f(ray)
            L = mi.Spectrum(0.0)
            beta = mi.Spectrum(1.0)
            depth = mi.UInt32(0)
            crossings = mi.UInt32(0)
            active = mi.Bool(active)
            # True once the path has had a non-specular vertex: from then on glass is crossed straight.
            scattered = mi.Bool(False)
            si_prev = dr.zeros(mi.Interaction3f)  # only what MIS needs (p, n, time, wavelengths)
            bsdf_pdf_prev = mi.Float(1.0)
            bsdf_delta_prev = mi.Bool(True)
            skip_em = mi.Bool(False)  # this ray's emitter hit was already counted by the reflection split
            emitters = scene.emitters() if self.all_emitters else []
            while active:
                si = scene.ray_intersect(ray, mi.RayFlags.All, True, active)
                bsdf = si.bsdf(ray)
                glass = si.is_valid() & mi.has_flag(bsdf.flags(), mi.BSDFFlags.DeltaTransmission)
                cross = active & glass & scattered
                vertex = active & ~cross

                # Emission seen by this ray (area lamp, or the sky when nothing is hit), MIS against the
                # emitter sample taken at the previous non-specular vertex.
                ds = mi.DirectionSample3f(scene, si, si_prev)
                em_on = vertex & ~bsdf_delta_prev
                if dr.hint(self.all_emitters, mode="scalar"):
                    em_pdf = ds.emitter.pdf_direction(si_prev, ds, em_on)  # every emitter is sampled
                else:
                    em_pdf = scene.pdf_emitter_direction(si_prev, ds, em_on)  # one emitter chosen at random
                mis = dr.select(bsdf_delta_prev, 1.0, _mis_weight(bsdf_pdf_prev, em_pdf))
                add_em = vertex & ~skip_em
                L = dr.select(add_em, L + beta * mis * ds.emitter.eval(si, add_em), L)

                # Straight crossing of glass after a non-specular vertex.
                beta = dr.select(cross, beta * glass_transmittance(si, bsdf, cross, as_entering=True), beta)
                crossings = dr.select(cross, crossings + 1, crossings)

                # A real scattering vertex: emitter sampling with the through-glass shadow ray, then BSDF sampling.
                go_on = vertex & si.is_valid() & (depth + 1 < self.max_depth)
                active_em = go_on & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
                if dr.hint(self.all_emitters, mode="scalar"):
                    for emitter in emitters:
                        ds_em, em_w = emitter.sample_direction(si, sampler.next_2d(), active_em)
                        L = self.add_direct(scene, ctx, si, bsdf, ds_em, em_w, beta, L, active_em)
                else:
                    ds_em, em_w = scene.sample_emitter_direction(si, sampler.next_2d(), False, active_em)
                    L = self.add_direct(scene, ctx, si, bsdf, ds_em, em_w, beta, L, active_em)

                # Reflection split on camera chains: the emitter seen in the mirror direction of a glass surface
                # is added with its exact Fresnel weight F (no Bernoulli choice); the sampled reflection ray then
                # skips that same emitter hit. Unbiased; removes the fireflies of lamp highlights in glass.
                split = go_on & glass & ~scattered
                if dr.hint(self.split_reflection, mode="scalar"):
                    F = 1.0 - glass_transmittance(si, bsdf, split)
                    probe = si.spawn_ray(si.to_world(mi.reflect(si.wi)))
                    psi = scene.ray_intersect(probe, mi.RayFlags.All, True, split)
                    Le_r = psi.emitter(scene, split).eval(psi, split)
                    L = dr.select(split, L + beta * F * Le_r, L)

                bs, bsdf_w = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), go_on)
                beta = dr.select(go_on, beta * bsdf_w, beta)
                delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
                reflected = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Reflection)
                skip_em = split & reflected & self.split_reflection
                d_next = dr.select(cross, ray.d, si.to_world(bs.wo))
                ray = si.spawn_ray(d_next)
                si_prev = dr.select(go_on, mi.Interaction3f(si), si_prev)
                bsdf_pdf_prev = dr.select(go_on, bs.pdf, bsdf_pdf_prev)
                bsdf_delta_prev = dr.select(go_on, delta, bsdf_delta_prev)
                scattered |= go_on & ~delta
                depth = dr.select(go_on, depth + 1, depth)
                alive = dr.max(mi.unpolarized_spectrum(beta)) > 0
                active = (go_on | (cross & (crossings < self.max_crossings))) & alive
            return L, mi.Bool(True), []

        def aov_names(self):
            return []

        def to_string(self):
            return f"GlassShadowIntegrator[max_depth={self.max_depth}]"

    mi.register_integrator(NAME, lambda props: GlassShadowIntegrator(props))
    return NAME


def register_glass_integrator() -> str:
    """Register ``glassloc_glass`` for the current Mitsuba variant (idempotent) and return its plugin name."""
    return _register(mi.variant())
