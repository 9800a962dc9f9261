# Screen-space ray-traced AO: Embree G-buffer with a second depth layer (a deep G-buffer,
# Mara et al. 2016) → min-depth MIP (hierarchical Z) → ao.ssrt (16 cosine rays a pixel
# marched against the depth buffer, each texel its tangent plane, solid up to the surface
# behind it or the radius) → XeGTAO's edge-aware 3x3 denoise → Blinn-Phong with and without
# AO. `--set ssrt.radius=1.5` (world units, the same distance as rtao.max_distance);
# `--set gbuffer.layers=1` runs on one layer (each texel then `thickness`, default the
# radius, deep); `--set ssrt.quality=high` for 32 rays.
name: ssrt
description: screen-space ray-traced AO (16 rays, Hi-Z, two depth layers), XeGTAO denoise, Blinn-Phong
nodes:
  gbuffer: {stage: gbuffer.embree, params: {layers: 2, layer_separation: 0.01}}
  hiz:
    stage: filter.depth_mip
    inputs: {depth: gbuffer.depth}
    params: {levels: 6, reduce: min}
  ssrt:
    stage: ao.ssrt
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth,
             mip: hiz.mip, depth2: gbuffer.depth2}
    params: {quality: medium, radius: 0.5, march: hiz, max_level: 5}
  denoise:
    stage: filter.xegtao_denoise
    inputs: {src: ssrt.ao, depth: gbuffer.depth}
    params: {blur_beta: 1.2, final: true}
  shade:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask, ao: denoise.out}
    params: {ambient: 0.3, shininess: 16, ao_power: 2.0}
  shade_no_ao:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask}
    params: {ambient: 0.3, shininess: 16}
outputs:
  ao_raw: ssrt.ao
  ao: denoise.out
  image: shade.color
  image_no_ao: shade_no_ao.color
