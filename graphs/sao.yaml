# Scalable Ambient Obscurance (McGuire, Mara and Luebke 2012, on the Alchemy AO estimator):
# Embree G-buffer → depth MIP chain (rotated-grid picks) → SAO from depth only, normals
# reconstructed from depth as McGuire's shader does (connect `normal: gbuffer.normal` to
# use the G-buffer's) → SAO's own separable blur (SAO_blur.pix: 2 x 9 taps, stride 2,
# depth falloff) → Blinn-Phong with and without AO.
name: sao
description: Scalable Ambient Obscurance (medium, 16 taps), SAO's blur in x then y, Blinn-Phong
nodes:
  gbuffer: {stage: gbuffer.embree}
  depth_mip:
    stage: filter.depth_mip
    inputs: {depth: gbuffer.depth}
    params: {levels: 6}
  sao:
    stage: ao.sao
    inputs: {depth: gbuffer.depth, mip: depth_mip.mip}
    params: {preset: medium, radius: 0.5, intensity: 1.0, contrast: 1, bias: 0.01,
             epsilon: 0.01, falloff: cut, max_mip_level: 5, log_max_offset: 3}
  blur_x:
    stage: filter.sao_blur
    inputs: {src: sao.ao, depth: gbuffer.depth}
    params: {axis: x, radius: 4, scale: 2, sigma: 3.0, offset: 0.3, depth_tolerance: 0.15}
  blur_y:
    stage: filter.sao_blur
    inputs: {src: blur_x.out, depth: gbuffer.depth}
    params: {axis: y, radius: 4, scale: 2, sigma: 3.0, offset: 0.3, depth_tolerance: 0.15}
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
  ao_raw: sao.ao
  ao: blur_y.out
  image: shade.color
  image_no_ao: shade_no_ao.color
