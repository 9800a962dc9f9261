# VBAO, visibility-bitmask AO (Therrien et al. 2023; cosine-measure sectors) → XeGTAO's
# edge-aware 3x3 denoise → Blinn-Phong with and without AO. `--set vbao.thickness=0.5`,
# `--set vbao.radius=1.5` (world units, the same distance as rtao.max_distance).
name: vbao
description: VBAO (high, 1x8 slices x steps, 32 cosine sectors, thickness 0.25), XeGTAO denoise, Blinn-Phong
nodes:
  gbuffer: {stage: gbuffer.embree}
  vbao:
    stage: ao.vbao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {quality: high, radius: 0.5, thickness: 0.25}
  denoise:
    stage: filter.xegtao_denoise
    inputs: {src: vbao.ao, depth: gbuffer.depth}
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
  ao_raw: vbao.ao
  ao: denoise.out
  image: shade.color
  image_no_ao: shade_no_ao.color
