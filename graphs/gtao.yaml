# GTAO (Jimenez et al. 2016, presets from bench/suite.yaml's front) → XeGTAO's edge-aware 3x3 denoise → Blinn-Phong
# with and without AO. `--set gtao.quality=ultra`, `--set gtao.radius=1.5` (world units,
# the same distance as rtao.max_distance). The falloff is off here: a hard cut at radius is
# what rtao's max_distance measures (bench/bench_accuracy.py: on the dragon the cut halves
# GTAO-high's error); `--set gtao.falloff=true` is XeGTAO's default.
name: gtao
description: GTAO (high, 2x4 slices x steps), XeGTAO denoise, Blinn-Phong shading
nodes:
  gbuffer: {stage: gbuffer.embree}
  gtao:
    stage: ao.gtao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth,
             albedo: gbuffer.albedo}
    params: {quality: high, radius: 0.5, falloff: false, multibounce: false}
  denoise:
    stage: filter.xegtao_denoise
    inputs: {src: gtao.ao, depth: gbuffer.depth}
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
  ao_raw: gtao.ao
  ao: denoise.out
  image: shade.color
  image_no_ao: shade_no_ao.color
