# GTAO at half resolution, as XeGTAO-style engines ship it: the G-buffer downsampled by a
# depth-aware pick (the top-left of each smooth 2x2, nearest/farthest in a checkerboard
# across depth edges), GTAO (high, 2x4) and its
# denoise on the half image, then a depth- and normal-aware upsample to full resolution.
name: gtao_half
description: GTAO (high, 2x4) at half resolution, XeGTAO denoise, joint bilateral upsample
nodes:
  gbuffer: {stage: gbuffer.embree}
  half:
    stage: gbuffer.downsample
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth,
             mask: gbuffer.mask, albedo: gbuffer.albedo}
    params: {pick: auto, edge_tolerance: 0.02}
  gtao:
    stage: ao.gtao
    inputs: {position: half.position, normal: half.normal, depth: half.depth,
             albedo: half.albedo}
    params: {quality: high, radius: 0.5, falloff: false, multibounce: false}
  denoise:
    stage: filter.xegtao_denoise
    inputs: {src: gtao.ao, depth: half.depth}
    params: {blur_beta: 1.2, final: true}
  upsample:
    stage: filter.upsample
    inputs: {src: denoise.out, depth_low: half.depth, normal_low: half.normal,
             depth: gbuffer.depth, normal: gbuffer.normal}
    params: {depth_sigma: 0.05, normal_power: 8}
  shade:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask, ao: upsample.out}
    params: {ambient: 0.3, shininess: 16, ao_power: 2.0}
outputs:
  ao_half: denoise.out
  ao: upsample.out
  image: shade.color
