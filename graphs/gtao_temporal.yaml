# GTAO as the paper ships it: one slice of 3 steps per frame (XeGTAO high's steps; unclamped
# above 1 and not normalised, so one slice is unbiased and the accumulation clamps
# instead), its noise varied frame to frame, accumulated by `filter.temporal` over up to
# 32 frames with reprojection and disocclusion tests, then XeGTAO's denoise. Render it with --frames N:
# on a single frame `temporal` passes its input through.
name: gtao_temporal
description: GTAO at 1 slice per frame + temporal accumulation, XeGTAO denoise, Blinn-Phong
nodes:
  gbuffer: {stage: gbuffer.embree}
  gtao:
    stage: ao.gtao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth,
             albedo: gbuffer.albedo}
    params: {quality: high, slices: 1, steps: 3, radius: 0.5, falloff: false, multibounce: false,
             clamp_above: false, normalize: false}
  temporal:
    stage: filter.temporal
    inputs: {src: gtao.ao, position: gbuffer.position, normal: gbuffer.normal,
             depth: gbuffer.depth, motion: gbuffer.motion}
    params: {max_frames: 32, depth_tolerance: 0.02, normal_threshold: 0.9, clamp_radius: 1}
  denoise:
    stage: filter.xegtao_denoise
    inputs: {src: temporal.out, depth: gbuffer.depth}
    params: {blur_beta: 1.2, final: true}
  shade:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask, ao: denoise.out}
    params: {ambient: 0.3, shininess: 16, ao_power: 2.0}
outputs:
  ao_raw: gtao.ao
  ao: denoise.out
  history_length: temporal.history_length
  image: shade.color
