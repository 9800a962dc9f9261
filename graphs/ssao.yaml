# The seed pipeline: Embree G-buffer → SSAO (Crytek/Chapman hemisphere) → separable
# bilateral blur → Blinn-Phong with and without AO (the "after" and "before" pictures).
name: ssao
description: seed SSAO, bilateral blur in x then y, Blinn-Phong shading
nodes:
  gbuffer: {stage: gbuffer.embree}
  ssao:
    stage: ao.ssao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {samples: 32, radius: 0.5, bias: 0.025, noise_size: 4}
  blur_x:
    stage: filter.bilateral
    inputs: {src: ssao.ao, depth: gbuffer.depth}
    params: {axis: x, radius: 4, sigma: 2.0, depth_threshold: 0.05}
  blur_y:
    stage: filter.bilateral
    inputs: {src: blur_x.out, depth: gbuffer.depth}
    params: {axis: y, radius: 4, sigma: 2.0, depth_threshold: 0.05}
  shade:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask, ao: blur_y.out}
    params: {ambient: 0.3, shininess: 16, ao_power: 2.0}
  shade_no_ao:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask}
    params: {ambient: 0.3, shininess: 16}
outputs:
  ao_raw: ssao.ao
  ao: blur_y.out
  image: shade.color
  image_no_ao: shade_no_ao.color
