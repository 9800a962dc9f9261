# The ray-traced AO reference: the G-buffer by Embree, then cosine-weighted hemisphere rays
# through the scene's BVH on the device. Every accuracy number clao reports is against this.
name: rtao
description: ray-traced AO reference (BVH in OpenCL), with its standard error
nodes:
  gbuffer: {stage: gbuffer.embree}
  rtao:
    stage: ao.rtao
    inputs: {position: gbuffer.position, normal: gbuffer.normal, depth: gbuffer.depth}
    params: {samples: 256, max_distance: inf, weighting: cosine}
  shade:
    stage: shade.blinn_phong
    inputs: {position: gbuffer.position, normal: gbuffer.normal, albedo: gbuffer.albedo,
             mask: gbuffer.mask, ao: rtao.ao}
outputs:
  ao: rtao.ao
  stderr: rtao.stderr
  image: shade.color
