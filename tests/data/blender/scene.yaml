# The scene of tools/blender_passes.py, for clao: flat faces only (a floor, a back wall and
# two boxes), so that Blender's mesh and clao's are the same triangles. Blender is Z-up; the
# script maps clao's (x, y, z) to Blender's (x, -z, y).
name: blender_boxes
camera: {position: [2.5, 2.0, 4.0], look_at: [0.0, 0.5, 0.0], up: [0, 1, 0], fov_y: 45,
         near: 0.1, far: 100}
image: {width: 96, height: 64}
objects:
  - {primitive: plane, name: floor, size: [8, 8], material: {albedo: [0.8, 0.8, 0.8]}}
  - primitive: plane
    name: back_wall
    size: [8, 4]
    transform: {rotate: [90, 0, 0], translate: [0, 2, -2]}
    material: {albedo: [0.7, 0.7, 0.75]}
  - primitive: box
    name: box_a
    extents: [1.0, 1.0, 1.0]
    transform: {translate: [-0.6, 0.5, -0.8], rotate: [0, 20, 0]}
    material: {albedo: [0.8, 0.3, 0.2]}
  - primitive: box
    name: box_b
    extents: [0.6, 1.4, 0.6]
    transform: {translate: [0.9, 0.7, -0.3]}
    material: {albedo: [0.2, 0.5, 0.8]}
ao_radius: 0.5
