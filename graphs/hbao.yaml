# HBAO (Bavoil and Sainz 2008; elevations from the plane perpendicular to the view vector)
# → HBAO+'s separable cross-bilateral blur → Blinn-Phong with and without AO.
# `--set hbao.quality=high`, `--set hbao.radius=1.5` (world units).
name: hbao
description: HBAO (medium, 2 directions x 8 steps), HBAO+ cross-bilateral blur x then y, Blinn-Phong
nodes:
  gbuffer: {stage: gbuffer.embree}
  hbao:
    stage: ao.hbao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {quality: medium, radius: 0.5, angle_bias: 0.1, falloff: true}
  blur_x:
    stage: filter.hbao_blur
    inputs: {src: hbao.ao, depth: gbuffer.depth}
    params: {axis: x, radius: 4, sharpness: 16.0}
  blur_y:
    stage: filter.hbao_blur
    inputs: {src: blur_x.out, depth: gbuffer.depth}
    params: {axis: y, radius: 4, sharpness: 16.0}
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
  ao_raw: hbao.ao
  ao: blur_y.out
  image: shade.color
  image_no_ao: shade_no_ao.color
