# The example plugin's technique in a full pipeline: Embree G-buffer → crease AO from depth
# → Blinn-Phong shading. Run with `clao render --graph <this file>`.
name: crease
description: depth-only crease AO (unsharp-masked depth, Luft et al. 2006), Blinn-Phong
nodes:
  gbuffer: {stage: gbuffer.embree}
  crease:
    stage: ao.crease
    inputs: {depth: gbuffer.depth}
    params: {radius: 0.5, strength: 1.0, half_window: 4, sigma: 2.0}
  shade:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask, ao: crease.ao}
outputs:
  ao: crease.ao
  image: shade.color
