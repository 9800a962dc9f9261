# The seed SSAO at 8 samples per frame (a quarter of `ssao`'s 32), its noise rotated frame
# to frame, accumulated by `filter.temporal` (reprojection, disocclusion tests, clamp) in
# place of the bilateral blur. Render it with --frames N: on a single frame `temporal`
# passes its input through.
name: ssao_temporal
description: SSAO at 8 samples per frame + temporal accumulation, Blinn-Phong shading
nodes:
  gbuffer: {stage: gbuffer.embree}
  ssao:
    stage: ao.ssao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {samples: 8, radius: 0.5, bias: 0.025, noise_size: 4}
  temporal:
    stage: filter.temporal
    inputs: {src: ssao.ao, position: gbuffer.position, normal: gbuffer.normal,
             depth: gbuffer.depth, motion: gbuffer.motion}
    params: {max_frames: 32, depth_tolerance: 0.02, normal_threshold: 0.9, clamp_radius: 1}
  shade:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask, ao: temporal.out}
    params: {ambient: 0.3, shininess: 16, ao_power: 2.0}
outputs:
  ao_raw: ssao.ao
  ao: temporal.out
  history_length: temporal.history_length
  image: shade.color
